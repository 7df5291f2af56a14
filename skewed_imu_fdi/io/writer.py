"""BagWriter: a rosbag2 bag (metadata version 9, MCAP) that appears only once complete."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Connection,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2 import storage_mcap as sm
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys.store import Typestore

from ._base import DEFAULT_QOS, IMU_TYPE, TYPESTORE, BagError, error_line, norm_topic
from .cdr import FAST_CODECS, encode_imu, encode_imu_rows
from .messages import imu


class BagWriter:
    """Write a rosbag2 bag (metadata version 9, MCAP storage) that appears only when complete.

    Use as a context manager::

        with BagWriter(Path('out/run1')) as bag:
            bag.add_topic('imu_array/rates', 'sensor_msgs/msg/JointState')
            bag.write('imu_array/rates', stamp_ns, joint_state(stamp_ns, 'imu_array', ids, m))

    Topic names are stored absolute (``/imu_array/rates``), as ``ros2 bag record`` does.
    """

    typestore: Typestore = TYPESTORE

    def __init__(self, path: Path | str, overwrite: bool = False) -> None:
        self.path = Path(path).absolute()
        self.overwrite = overwrite
        if self.path.name in ("", ".", ".."):
            raise BagError(f"not a usable bag path: {path}")
        self._check_target()
        self._partial: Path | None = None
        self._writer: Writer | None = None
        self._connections: dict[str, Connection] = {}

    def _check_target(self) -> None:
        if (self.path.exists() or self.path.is_symlink()) and not self.overwrite:
            raise BagError(f"{self.path} exists already; refusing to overwrite it")

    def __enter__(self) -> BagWriter:
        if self._writer is not None:
            raise BagError(f"bag {self.path} is already open")
        self._check_target()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._partial = Path(
                tempfile.mkdtemp(prefix=f".{self.path.name}.partial-", dir=self.path.parent)
            )
            writer = Writer(
                self._partial / self.path.name, version=9, storage_plugin=StoragePlugin.MCAP
            )
            writer.open()
        except Exception as err:
            self._discard()
            raise BagError(f"cannot create bag {self.path}: {error_line(err)}") from err
        self._writer = writer
        self._connections = {}
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        writer, self._writer = self._writer, None
        if writer is None:
            return False
        if exc_type is not None:
            try:
                writer.abort()
            finally:
                self._discard()
            return False
        try:
            writer.close()
            self._commit()
        except BagError:
            self._discard()
            raise
        except Exception as err:
            self._discard()
            raise BagError(f"cannot finish bag {self.path}: {error_line(err)}") from err
        return False

    def _commit(self) -> None:
        assert self._partial is not None
        built = self._partial / self.path.name
        old: Path | None = None
        if self.path.exists() or self.path.is_symlink():
            if not self.overwrite:
                raise BagError(f"{self.path} appeared while writing; refusing to overwrite it")
            old = self._partial / ".replaced"
            os.rename(self.path, old)
        try:
            os.rename(built, self.path)
        except OSError:
            if old is not None:
                os.rename(old, self.path)
            raise
        self._discard()

    def _discard(self) -> None:
        partial, self._partial = self._partial, None
        if partial is not None:
            shutil.rmtree(partial, ignore_errors=True)

    def _open_writer(self) -> Writer:
        if self._writer is None:
            raise BagError(f"bag {self.path} is not open (use BagWriter as a context manager)")
        return self._writer

    def add_topic(self, name: str, msgtype: str, qos: str | None = None) -> None:
        """Add a topic of a Jazzy message type.

        ``qos`` is the offered QoS profile list as rosbag2 stores it in ``metadata.yaml``: a YAML
        list of profiles with numeric (version 8) or named (version 9) enums. By default:
        reliable, volatile, what ``ros2 bag record`` stores for a default publisher.
        """
        writer = self._open_writer()
        topic = norm_topic(name)
        if topic in self._connections:
            raise BagError(f"topic {topic} added twice")
        if msgtype not in TYPESTORE.types:
            raise BagError(f"unknown message type {msgtype!r} (not in the ROS 2 Jazzy type store)")
        try:
            profiles = parse_qos(qos) if qos else [DEFAULT_QOS]
        except Exception as err:
            raise BagError(f"bad QoS profile for {topic}: {error_line(err)}") from err
        self._connections[topic] = writer.add_connection(
            topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=profiles
        )

    def _connection(self, topic: str) -> Connection:
        self._open_writer()
        try:
            return self._connections[norm_topic(topic)]
        except KeyError:
            raise BagError(f"topic {norm_topic(topic)} was not added to {self.path}") from None

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialize ``msg`` (a rosbags message object) and write it with log time ``stamp_ns``."""
        conn = self._connection(topic)
        msgtype = getattr(msg, "__msgtype__", None)
        if msgtype != conn.msgtype:
            raise BagError(f"topic {conn.topic} takes {conn.msgtype}, got {msgtype or type(msg)}")
        try:
            data = TYPESTORE.serialize_cdr(msg, conn.msgtype)
        except Exception as err:
            raise BagError(f"cannot serialize {conn.msgtype}: {error_line(err)}") from err
        self._write(conn, stamp_ns, data)

    def write_imu(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        angular_velocity: Sequence[float] | np.ndarray,
        covariance: Sequence[float] | np.ndarray,
    ) -> None:
        """Write ``imu(stamp_ns, frame_id, angular_velocity, covariance)`` at log time
        ``stamp_ns``, the same bytes as :meth:`write` makes, several times faster."""
        conn = self._connection(topic)
        if conn.msgtype != IMU_TYPE:
            raise BagError(f"topic {conn.topic} takes {conn.msgtype}, got {IMU_TYPE}")
        if not FAST_CODECS:
            self.write(topic, stamp_ns, imu(stamp_ns, frame_id, angular_velocity, covariance))
            return
        self._write(conn, stamp_ns, encode_imu(stamp_ns, frame_id, angular_velocity, covariance))

    def write_imu_many(self, topic: str, stamps_ns: np.ndarray, frame_id: str,
                       angular_velocities: np.ndarray, covariances: np.ndarray) -> None:
        """:meth:`write_imu` of many messages (stamps B, rates B × 3, covariances B × 3 × 3
        or one 3 × 3 for all), encoded at once (`encode_imu_rows`) and written as one run of MCAP
        records: the same bag, byte for byte."""
        conn = self._connection(topic)
        if conn.msgtype != IMU_TYPE:
            raise BagError(f"topic {conn.topic} takes {conn.msgtype}, got {IMU_TYPE}")
        if not FAST_CODECS:
            cov = np.broadcast_to(np.asarray(covariances).reshape(-1, 9),
                                  (len(stamps_ns), 9))
            for stamp, w, c in zip(stamps_ns, angular_velocities, cov, strict=True):
                self.write_imu(topic, int(stamp), frame_id, w, c)
            return
        writer = self._open_writer()
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        if not stamps.size:
            return
        if int(stamps.min()) < 0:
            raise BagError(f"negative log time {int(stamps.min())} ns")
        rows = encode_imu_rows(stamps, frame_id, angular_velocities, covariances)
        if not _write_records(writer, conn, stamps, rows):
            for stamp, data in zip(stamps.tolist(), rows, strict=True):
                writer.write(conn, stamp, data.tobytes())

    def write_raw(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write an already CDR-serialized message."""
        self._write(self._connection(topic), stamp_ns, data)

    def _write(self, conn: Connection, stamp_ns: int, data: bytes | memoryview) -> None:
        stamp_ns = int(stamp_ns)
        if stamp_ns < 0:
            raise BagError(f"negative log time {stamp_ns} ns")
        self._open_writer().write(conn, stamp_ns, data)


#: rosbags' MCAP writer closes a chunk after the message that takes it past this many bytes
_CHUNK_BYTES = 2**20


def _write_records(writer: Writer, conn: Connection, stamps: np.ndarray, rows: np.ndarray
                   ) -> bool:
    """``writer.write(conn, stamp, row)`` of every row (messages of one size), its MCAP
    message records built at once: the same bytes, chunks and index as those calls make
    (rosbags' McapWriter.write, reproduced on its own state). False, writing nothing, where
    the storage is not that writer (the caller then writes one message at a time)."""
    storage = writer.storage
    if type(storage) is not sm.McapWriter or writer.compression_mode == CompressionMode.MESSAGE \
            or conn not in writer.connections:
        return False
    B, size = rows.shape
    if not B:
        return True
    R = 31 + size  # opcode, length, channel id, sequence, log and publish time, data
    rec = np.zeros((B, R), dtype=np.uint8)
    rec[:, 0] = 0x05
    rec[:, 1:9] = np.frombuffer((22 + size).to_bytes(8, "little"), dtype=np.uint8)
    rec[:, 9:11] = np.frombuffer(conn.id.to_bytes(2, "little"), dtype=np.uint8)
    times = stamps.astype("<u8").view(np.uint8).reshape(B, 8)
    rec[:, 15:23] = times
    rec[:, 23:31] = times
    rec[:, 31:] = rows
    stamp_list = stamps.tolist()
    i = 0
    while i < B:
        chunk = storage.chunk
        t0 = chunk.bio.tell()
        # up to the one that closes the chunk (the first, if the chunk is past it already)
        k = min(B - i, max(1, (_CHUNK_BYTES - t0) // R + 1))
        part = stamp_list[i : i + k]
        lo, hi = min(part), max(part)
        storage.message_start_time = min(lo, storage.message_start_time)
        storage.message_end_time = max(hi, storage.message_end_time)
        storage.channel_stats[conn.id] += k
        chunk.message_start_time = min(lo, chunk.message_start_time)
        chunk.message_end_time = max(hi, chunk.message_end_time)
        chunk.msgs[conn.id].extend(zip(part, range(t0, t0 + k * R, R), strict=True))
        chunk.bio.write(rec[i : i + k].data)
        if chunk.bio.tell() > _CHUNK_BYTES:
            storage.close_chunk()
        i += k
    writer.counts[conn.id] += B
    lo, hi = min(stamp_list), max(stamp_list)  # Writer.write's own, for metadata.yaml
    writer.min_timestamp = min(lo, writer.min_timestamp)
    writer.max_timestamp = max(hi, writer.max_timestamp)
    return True
