"""MCAP files built by hand (ros2 profile, uncompressed chunks), for readers' edge cases that
no writer makes on purpose: log times past 2**63, chunks listed twice in the summary, message
indexes dropped. (Adapted from the harness a review of the chunk reader attacked it with.)"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from skewed_imu_fdi.io._base import TYPESTORE

JS = "sensor_msgs/msg/JointState"
MAGIC = b"\x89MCAP0\r\n"
MSGDEF = TYPESTORE.generate_msgdef(JS, ros_version=2)[0]
IDS = ("gyro_1", "gyro_2", "gyro_3", "gyro_4", "gyro_5", "gyro_6")


def _s(x: str | bytes) -> bytes:
    b = x.encode() if isinstance(x, str) else x
    return struct.pack("<I", len(b)) + b


def _rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def schema_record(sid: int = 1) -> bytes:
    return _rec(0x03, struct.pack("<H", sid) + _s(JS) + _s("ros2msg") + _s(MSGDEF))


def channel_record(cid: int = 1, sid: int = 1, topic: str = "/imu_array/rates") -> bytes:
    meta = _s("offered_qos_profiles") + _s("")
    return _rec(0x04, struct.pack("<HH", cid, sid) + _s(topic) + _s("cdr") +
                struct.pack("<I", len(meta)) + meta)


def joint_state(stamp: int, names: Sequence[str] = IDS) -> bytes:
    """CDR of a JointState stamped `stamp` ns, velocities 0, 1, ... plus the stamp in ns·1e-9."""
    T = TYPESTORE.types
    msg = T[JS](header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="imu_array"), name=list(names),
        position=np.zeros(0), velocity=np.arange(len(names), dtype=float) + stamp * 1e-9,
        effort=np.zeros(0))
    return bytes(TYPESTORE.serialize_cdr(msg, JS))


def build(path: Path, chunks: Sequence[Sequence[tuple[int, bytes]]], *,
          indexed: bool = True, chunk_order: Sequence[int] | None = None,
          index: Callable[[list[tuple[int, int]]], list[tuple[int, int]]] | None = None
          ) -> Path:
    """An MCAP file of one JointState channel (id 1): each chunk's messages as (log time,
    CDR), after the schema and channel records; with message indexes or without (then an
    index offset of 0, which rosbags' reader takes as "walk the chunk"); the
    summary's chunk index in `chunk_order` (entries may repeat)."""
    out = bytearray(MAGIC)
    out += _rec(0x01, _s("ros2") + _s("handmade"))
    entries = []
    for messages in chunks:
        inner = bytearray(schema_record() + channel_record())
        where: list[tuple[int, int]] = []
        for t, data in messages:
            where.append((t, len(inner)))
            inner += _rec(0x05, struct.pack("<HIQQ", 1, 0, t, t) + data)
        times = [t for t, _ in messages]
        start, end = min(times), max(times)
        body = struct.pack("<QQQI", start, end, len(inner), zlib.crc32(inner)) + _s("") + \
            struct.pack("<Q", len(inner)) + bytes(inner)
        chunk_start = len(out)
        out += _rec(0x06, body)
        chunk_end = len(out)
        # without indexes, a channel entry that points nowhere: rosbags then counts the
        # channel's messages as present and reads the chunk, record by record
        offsets: list[tuple[int, int]] = [] if indexed else [(1, 0)]
        if indexed:
            pairs = where if index is None else index(where)
            offsets.append((1, len(out)))
            out += _rec(0x07, struct.pack("<HI", 1, 16 * len(pairs)) +
                        b"".join(struct.pack("<QQ", t, o) for t, o in pairs))
        entries.append(struct.pack("<QQQQ", start, end, chunk_start, chunk_end - chunk_start) +
                       struct.pack("<I", 10 * len(offsets)) +
                       b"".join(struct.pack("<HQ", c, o) for c, o in offsets) +
                       struct.pack("<Q", len(out) - chunk_end) + _s("") +
                       struct.pack("<QQ", len(inner), len(inner)))
    out += _rec(0x0F, struct.pack("<I", 0))  # data end
    summary = len(out)
    out += schema_record() + channel_record()
    for i in (range(len(entries)) if chunk_order is None else chunk_order):
        out += _rec(0x08, entries[i])
    out += _rec(0x02, struct.pack("<QQI", summary, 0, 0)) + MAGIC
    path.write_bytes(bytes(out))
    return path


def stamps_and_times(blocks: Any) -> list[tuple[int, int]]:
    return [(int(s), int(t)) for b in blocks
            for s, t in zip(b.stamps_ns.tolist(), b.log_times_ns.tolist(), strict=True)]
