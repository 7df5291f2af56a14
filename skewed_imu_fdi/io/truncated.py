"""Bags cut short: an MCAP file without its closing magic, read up to its last complete
record.

The records are walked by the ``mcap`` library's :class:`~mcap.stream_reader.StreamReader`,
the file's records and each chunk's alike (:func:`_records`). The reader takes a short read
for the whole (a message cut in its data would come out shorter), so it reads through
:class:`_Whole`, which stops the walk at the first record that the bytes do not hold.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from io import BytesIO
from pathlib import Path
from typing import IO

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, McapRecord, Message, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, get_chunk_data_stream

from ._base import JOINT_STATE_TYPE, TYPESTORE, BagError, BagTruncated, error_line, norm_topic
from .cdr import JointStateDecoder
from .messages import RatesMsg

_MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_truncated_mcap(path: Path) -> bool:
    """An MCAP file (opening magic, or a part of it) that lacks its closing magic."""
    try:
        with path.open("rb") as f:
            head = f.read(MAGIC_SIZE)
            if head != _MCAP_MAGIC:
                return _MCAP_MAGIC.startswith(head)  # cut in the magic
            size = f.seek(0, os.SEEK_END)
            if size < 2 * MAGIC_SIZE:
                return True
            f.seek(size - MAGIC_SIZE)
            return f.read(MAGIC_SIZE) != _MCAP_MAGIC
    except OSError:
        return False


def truncated_mcap_storage(path: Path) -> list[Path] | None:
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
    return files if any(is_truncated_mcap(f) for f in files) else None


class _Cut(Exception):
    """The bytes end inside a record."""


class _Whole:
    """A stream for StreamReader that gives every read in full or raises :class:`_Cut`,
    counting the bytes it gave: ``offset`` is where the reader is."""

    def __init__(self, stream: IO[bytes], offset: int) -> None:
        self._stream = stream
        self.offset = offset

    def read(self, size: int) -> bytes:
        if size < 0:  # a message record shorter than a message's fields
            raise ValueError(f"a record's fields overrun it at byte {self.offset}")
        data = self._stream.read(size)
        if len(data) < size:
            raise _Cut
        self.offset += size
        return data


def _records(stream: IO[bytes], size: int, offset: int = 0
             ) -> Iterator[tuple[McapRecord, int]]:
    """(record, offset of its end) of each complete record of ``stream`` (``size`` bytes,
    read from ``offset`` on, after any magic), in order, up to the first record cut short."""
    whole = _Whole(stream, offset)
    reader = StreamReader(whole, skip_magic=True, emit_chunks=True, record_size_limit=size)
    try:
        for record in reader.records:
            yield record, whole.offset
    except (_Cut, McapError):  # McapError: a length past the end, no magic after a footer
        return


class McapScan:
    """Sequential read of one MCAP file up to its last complete record, streamed from disk
    (one record in memory at a time, a chunk being one record)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.complete = False
        self.size = 0  # bytes of the file
        self.good = 0  # bytes up to the end of the last complete top-level record

    def channel(self, cid: int) -> tuple[Channel | None, Schema | None]:
        """Channel ``cid`` and its schema, as far as the file declared them before."""
        channel = self.channels.get(cid)
        return channel, self.schemas.get(channel.schema_id) if channel else None

    def _keep(self, record: McapRecord) -> Iterator[tuple[int, int, bytes]]:
        """The message of a record; schemas and channels are remembered."""
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Message):
            yield record.channel_id, record.log_time, record.data

    def _inner(self, data: bytes) -> Iterator[tuple[int, int, bytes]]:
        """The messages of a chunk's records, up to any break."""
        for record, _end in _records(BytesIO(data), len(data)):
            yield from self._keep(record)  # a chunk inside a chunk counts for nothing

    def _cut_chunk(self, rest: bytes) -> Iterator[tuple[int, int, bytes]]:
        """The complete records of an uncompressed chunk cut short (``rest``: the file from
        the chunk's opcode on)."""
        stream = ReadDataStream(BytesIO(rest))  # its short reads give what the file has
        try:
            if stream.read1() != Opcode.CHUNK:
                return
            stream.read8()
            chunk = Chunk.read(stream)
        except Exception:  # the cut is inside the chunk's own header
            return
        if chunk.compression == "":
            yield from self._inner(chunk.data)

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time, data) of every complete message, in file order."""
        with self.path.open("rb") as f:
            self.size = f.seek(0, os.SEEK_END)
            f.seek(0)
            head = f.read(MAGIC_SIZE)
            if head != _MCAP_MAGIC:
                if _MCAP_MAGIC.startswith(head):
                    return  # cut inside the opening magic: nothing was recorded
                raise BagError(f"cannot read bag {self.path}: not an MCAP file")
            self.good = MAGIC_SIZE
            for record, end in _records(f, self.size, self.good):
                if isinstance(record, Chunk):
                    stream, size = get_chunk_data_stream(record)
                    yield from self._inner(stream.read(size) if size else b"")
                else:
                    yield from self._keep(record)
                self.good = end
                if isinstance(record, DataEnd):
                    self.complete = True
                    return
            f.seek(self.good)  # the record at the break: a chunk's complete records count
            yield from self._cut_chunk(f.read())


def recover_rates(path: Path, files: Sequence[Path], topic: str) -> Iterator[RatesMsg]:
    """read_rates for a bag with a truncated MCAP file: every message before the break."""
    decode = JointStateDecoder()
    for log_ns, raw in recover_raw(path, files, topic):
        yield decode_rates(path, decode, log_ns, raw)


def decode_rates(path: Path, decode: JointStateDecoder, log_ns: int, raw: bytes) -> RatesMsg:
    """One JointState of a truncated bag's rates topic: the fast decoder's, else rosbags'."""
    got = decode(raw)
    msg = None
    if got is None:
        try:
            msg = TYPESTORE.deserialize_cdr(raw, JOINT_STATE_TYPE)
        except Exception as err:
            raise BagError(f"cannot read bag {path}: {error_line(err)}") from err
    return RatesMsg.of(log_ns, got, msg)


def recover_raw(path: Path, files: Sequence[Path], topic: str) -> Iterator[tuple[int, bytes]]:
    """(log time, CDR) of every message of `topic` before the break of a bag with a truncated
    MCAP file, then BagTruncated."""
    want = norm_topic(topic)
    count = 0
    breaks: list[str] = []
    summary_only: list[str] = []
    seen_topics: set[str] = set()
    for f in files:
        scan = McapScan(f)
        try:
            for cid, log_ns, raw in scan.messages():
                channel, schema = scan.channel(cid)
                t = channel.topic if channel else ""
                seen_topics.add(t)
                if norm_topic(t) != want:
                    continue
                msgtype = schema.name if schema else ""
                encoding = channel.message_encoding if channel else ""
                if msgtype != JOINT_STATE_TYPE or encoding != "cdr":
                    raise BagError(f"topic {want} in bag {path} is {msgtype or 'untyped'} "
                                   f"({encoding}), expected {JOINT_STATE_TYPE}")
                count += 1
                yield log_ns, raw
        except ValueError as err:  # a record that says more than it holds (UnicodeDecodeError)
            raise BagError(f"cannot read bag {path}: {f.name}: {error_line(err)}") from err
        if not scan.complete:
            breaks.append(f"{f.name} stops mid-record after {scan.size} bytes"
                          if scan.good < scan.size else
                          f"{f.name} ends without its summary after {scan.size} bytes")
        elif is_truncated_mcap(f):  # every message is there; the summary after them is cut
            summary_only.append(f"{f.name}'s summary (index and statistics) is cut short "
                                f"after {scan.size} bytes")
    if not count and not any(norm_topic(t) == want for t in seen_topics):
        there = ", ".join(sorted(norm_topic(t) for t in seen_topics if t)) or "none"
        raise BagError(f"topic {want} not in bag {path} (truncated: {'; '.join(breaks)}; "
                       f"topics before the break: {there})")
    if not breaks:
        raise BagTruncated(f"bag {path} is truncated ({'; '.join(summary_only)}): the {count} "
                           f"messages of {want} are all there (`record --recover` rebuilds "
                           "the summary)", count)
    raise BagTruncated(f"bag {path} is truncated ({'; '.join(breaks + summary_only)}): read "
                       f"the {count} messages of {want} before the break, the rest is lost",
                       count)
