"""Bags cut short: an MCAP file without its closing magic, read up to its last complete
record."""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml

from ._base import JOINT_STATE_TYPE, TYPESTORE, BagError, BagTruncated, _norm_topic, _one_line
from .cdr import JointStateDecoder
from .messages import RatesMsg

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD = struct.Struct("<BQ")  # opcode, body length
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x0F


def _is_truncated_mcap(path: Path) -> bool:
    """An MCAP file (opening magic, or a part of it) that lacks its closing magic."""
    try:
        with path.open("rb") as f:
            head = f.read(8)
            if head != _MCAP_MAGIC:
                return len(head) < 8 and _MCAP_MAGIC.startswith(head)  # cut in the magic
            size = f.seek(0, os.SEEK_END)
            if size < 16:
                return True
            f.seek(size - 8)
            return f.read(8) != _MCAP_MAGIC
    except OSError:
        return False


def _truncated_mcap_storage(path: Path) -> list[Path] | None:
    """The MCAP files of a bag if one of them is truncated, else None (the normal readers)."""
    if path.is_file() and path.suffix == ".mcap":
        files = [path]
    elif path.is_dir() and (path / "metadata.yaml").is_file():
        try:
            info = yaml.safe_load((path / "metadata.yaml").read_text())[
                "rosbag2_bagfile_information"]
            if info.get("storage_identifier") != "mcap" or \
                    (info.get("compression_mode") or "").lower() not in ("", "none"):
                return None
            files = [path / Path(rel).name for rel in info["relative_file_paths"]]
        except Exception:  # let the normal reader say what is wrong
            return None
    else:
        return None
    return files if any(_is_truncated_mcap(f) for f in files) else None


class _McapScan:
    """Sequential read of one MCAP file up to its last complete record, streamed from disk
    (one record in memory at a time, a chunk being one record)."""

    def __init__(self, path: Path) -> None:
        from mcap.data_stream import ReadDataStream
        from mcap.records import Channel, Chunk, Message, Schema

        self._stream = ReadDataStream
        self._types = Channel, Chunk, Message, Schema
        self.path = path
        self.schemas: dict[int, tuple[str, str, bytes]] = {}  # name, encoding, data
        self.channels: dict[int, tuple[str, str, int, dict[str, str]]] = {}
        #: topic, message encoding, schema id, metadata (offered_qos_profiles)
        self.complete = False
        self.size = 0  # bytes of the file
        self.good = 0  # bytes up to the end of the last complete top-level record

    def _body(self, cls: Any, body: bytes, *args: Any) -> Any:
        from io import BytesIO

        return cls.read(self._stream(BytesIO(body)), *args)

    def _record(self, op: int, body: bytes, length: int, top: bool
                ) -> Iterator[tuple[int, int, bytes]]:
        """The message(s) of one complete record; schemas and channels are remembered."""
        Channel, Chunk, Message, Schema = self._types
        if op == _OP_SCHEMA:
            rec = self._body(Schema, body)
            self.schemas[rec.id] = (rec.name, rec.encoding, bytes(rec.data))
        elif op == _OP_CHANNEL:
            rec = self._body(Channel, body)
            self.channels[rec.id] = (rec.topic, rec.message_encoding, rec.schema_id,
                                     dict(rec.metadata))
        elif op == _OP_MESSAGE:
            rec = self._body(Message, body, length)
            yield rec.channel_id, rec.log_time, rec.data
        elif op == _OP_CHUNK and top:
            chunk = self._body(Chunk, body)
            from mcap.stream_reader import get_chunk_data_stream

            stream, size = get_chunk_data_stream(chunk)
            yield from self._walk(stream.read(size) if size else b"")

    def _walk(self, buf: bytes) -> Iterator[tuple[int, int, bytes]]:
        """The messages of a chunk's records, up to the break."""
        pos, end = 0, len(buf)
        while pos + _RECORD.size <= end:
            op, length = _RECORD.unpack_from(buf, pos)
            body_end = pos + _RECORD.size + length
            if body_end > end:
                break
            yield from self._record(op, buf[pos + _RECORD.size : body_end], length, False)
            pos = body_end

    def _partial_chunk(self, body: bytes) -> Iterator[tuple[int, int, bytes]]:
        Chunk = self._types[1]
        try:
            chunk = self._body(Chunk, body)
        except Exception:  # the cut is inside the chunk's own header
            return
        if chunk.compression == "":
            yield from self._walk(chunk.data)

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time, data) of every complete message, in file order."""
        with self.path.open("rb") as f:
            self.size = f.seek(0, os.SEEK_END)
            f.seek(0)
            head = f.read(8)
            if head != _MCAP_MAGIC:
                if len(head) < 8 and _MCAP_MAGIC.startswith(head):
                    return  # cut inside the opening magic: nothing was recorded
                raise BagError(f"cannot read bag {self.path}: not an MCAP file")
            pos = self.good = 8
            while True:
                head = f.read(_RECORD.size)
                if len(head) < _RECORD.size:
                    return
                op, length = _RECORD.unpack(head)
                if length > self.size - pos - _RECORD.size:  # cut: what is left of it
                    if op == _OP_CHUNK:  # a cut chunk: its complete records still count
                        yield from self._partial_chunk(f.read())
                    return
                body = f.read(length)
                pos += _RECORD.size + length
                if op == _OP_DATA_END:
                    self.good = pos
                    self.complete = True
                    return
                yield from self._record(op, body, length, True)
                self.good = pos


def _recover_rates(path: Path, files: Sequence[Path], topic: str) -> Iterator[RatesMsg]:
    """read_rates for a bag with a truncated MCAP file: every message before the break."""
    want = _norm_topic(topic)
    decode = JointStateDecoder()
    count = 0
    breaks = []
    seen_topics: set[str] = set()
    for f in files:
        scan = _McapScan(f)
        try:
            for cid, log_ns, raw in scan.messages():
                t, encoding, schema_id, _ = scan.channels.get(cid, ("", "", 0, {}))
                seen_topics.add(t)
                if _norm_topic(t) != want:
                    continue
                msgtype = scan.schemas.get(schema_id, ("",))[0]
                if msgtype != JOINT_STATE_TYPE or encoding != "cdr":
                    raise BagError(f"topic {want} in bag {path} is {msgtype or 'untyped'} "
                                   f"({encoding}), expected {JOINT_STATE_TYPE}")
                got = decode(raw)
                msg = None
                if got is None:
                    try:
                        msg = TYPESTORE.deserialize_cdr(raw, JOINT_STATE_TYPE)
                    except Exception as err:
                        raise BagError(f"cannot read bag {path}: {_one_line(err)}") from err
                count += 1
                yield RatesMsg.of(log_ns, got, msg)
        except (struct.error, UnicodeDecodeError, ValueError) as err:
            raise BagError(f"cannot read bag {path}: {f.name}: {_one_line(err)}") from err
        if not scan.complete:
            breaks.append(f"{f.name} stops mid-record after {scan.size} bytes"
                          if scan.good < scan.size else
                          f"{f.name} ends without its summary after {scan.size} bytes")
    if not count and not any(_norm_topic(t) == want for t in seen_topics):
        there = ", ".join(sorted(_norm_topic(t) for t in seen_topics if t)) or "none"
        raise BagError(f"topic {want} not in bag {path} (truncated: {'; '.join(breaks)}; "
                       f"topics before the break: {there})")
    raise BagTruncated(f"bag {path} is truncated ({'; '.join(breaks)}): read the {count} "
                       f"messages of {want} before the break, the rest is lost", count)
