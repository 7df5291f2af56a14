"""A faster message source for rosbags' MCAP storage: the same messages in the same order as
`rosbags.rosbag2.Reader.messages`, with each decompressed chunk's records parsed by
`struct.unpack_from` over its bytes instead of a `BytesIO` read per field (rosbags'
`storage_mcap.msgsrc`, about 40 % of replay's time without compensation).

It reads rosbags' own index of the file (its chunks, channels and connections) and uses its
decompression and checks; a chunk whose records do not parse cleanly is handed back to
rosbags' `msgsrc` whole, and a bag this does not cover (per-message compression, a SQLite
storage, an MCAP file without chunk indexes) is read by rosbags as before
(`fast_messages`).

`fast_chunks` gives the same messages a chunk at a time, as arrays (`ChunkMessages`): where a
chunk's message index lists exactly its message records (checked against the records), they
are located without a Python step per message, for decoders that work on many at once.
"""

from __future__ import annotations

import dataclasses
import heapq
import struct
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader
from rosbags.rosbag2 import storage_mcap as sm
from rosbags.rosbag2.reader import DirectoryReader

_U32 = struct.Struct("<I")
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MESSAGE_OP = 0x05
_INDEX = struct.Struct("<BQHI")  # message index: opcode 0x07, length, channel id, bytes
_INDEX_OP = 0x07
#: a message record's opcode, length, channel id, sequence, log time and publish time
_HEAD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                  ("log_time", "<u8"), ("publish_time", "<u8")])
_HEAD_SIZE = _HEAD.itemsize  # 31: the data follows
#: messages packed per ChunkMessages where a source has no chunks of its own
PACK = 4096


def _chunk_messages(chunk: sm.ChunkInfo, channel_map: dict[int, Connection], bio: Any
                    ) -> Iterator[sm.Msg]:
    """`storage_mcap.msgsrc(chunk, channel_map, ...)` over the chunk's whole time range."""
    yield sm.Msg(chunk.message_start_time, 0, None, None)
    raw = _decompressed(chunk, bio)
    start, stop = chunk.message_start_time, chunk.message_end_time + 1
    offset = chunk.chunk_start_offset
    messages: list[sm.Msg] = []
    record, message = _RECORD.unpack_from, _MESSAGE.unpack_from
    pos, end = 0, chunk.uncompressed_size
    try:
        while pos < end:
            op, size = record(raw, pos)
            body = pos + 9
            pos = body + size
            if pos > end:
                raise ValueError("a record runs past the chunk")
            if op == _MESSAGE_OP:
                if size < 22:
                    raise ValueError("a message record too short")
                channel, _, log_time, _ = message(raw, body)
                if start <= log_time < stop and channel in channel_map:
                    messages.append(sm.Msg(log_time, offset, channel_map[channel],
                                           raw[body + 22 : pos]))
    except (struct.error, ValueError):
        # something rosbags reads its own way, or refuses with its own words: let it
        theirs = sm.msgsrc(chunk, channel_map, start, stop, bio)
        next(theirs)  # its own sentinel, ours went out already
        yield from theirs
        return
    yield from sorted(messages, key=lambda x: x.timestamp)


def _storage_messages(storage: Any, conns: Sequence[Connection]
                      ) -> Iterator[tuple[Connection, int, bytes]]:
    """`storage.messages(conns)` of one rosbags MCAP storage (the whole time range)."""
    if not isinstance(storage, sm.McapReader) or not storage.chunks:
        yield from storage.messages(conns)
        return
    channel_map = {c.id: c for c in conns}
    sources = [_chunk_messages(x, channel_map, storage.bio) for x in storage.chunks
               if any(x.channel_count.get(cid, 0) for cid in channel_map)]
    for timestamp, offset, connection, data in heapq.merge(*sources):
        if offset:
            yield connection, timestamp, data


def _parts(reader: Any, conns: Sequence[Connection]
           ) -> list[tuple[Any, list[Connection], dict[int, Connection]]] | None:
    """The storages `fast_messages` reads one after the other for `reader.messages(conns)`:
    (storage, its connections wanted, their ids to `conns`' own), or None where it leaves the
    reading to rosbags."""
    if not isinstance(reader, Reader) or not conns:
        return None
    storage = reader.storage
    if isinstance(storage, sm.McapReader):
        return [(storage, list(conns), {c.id: c for c in conns})]
    if not isinstance(storage, DirectoryReader) or \
            storage.metadata.compression_mode == "message":
        return None
    parts = []
    for part in storage.storages:  # DirectoryReader.messages, its connections mapped back
        connmap = {}
        for x in part.connections:
            for y in conns:
                if y.topic == x.topic and y.msgtype == x.msgtype and y.ext == x.ext and (
                        not x.digest or not y.digest or y.digest == x.digest):
                    connmap[x.id] = y
                    break
        mine = [x for x in part.connections if x.id in connmap]
        if mine:
            parts.append((part, mine, connmap))
    return parts


def fast_messages(reader: Any, conns: Sequence[Connection]
                  ) -> Iterator[tuple[Connection, int, bytes]]:
    """`reader.messages(connections=conns)` (an open rosbags rosbag2 Reader): the same
    (connection, log time, raw bytes) in the same order, MCAP chunks parsed faster."""
    parts = _parts(reader, conns)
    if parts is None:
        yield from reader.messages(connections=conns)
        return
    for part, mine, connmap in parts:
        for conn, timestamp, data in _storage_messages(part, mine):
            yield connmap[conn.id], timestamp, data


@dataclasses.dataclass(frozen=True, slots=True)
class ChunkMessages:
    """Messages of one chunk (or of a run of messages), in the order of `fast_messages`:
    message i is ``data[starts[i] : starts[i] + sizes[i]]``, of connection
    ``conns[which[i]]``, logged at ``log_times[i]``."""

    data: np.ndarray  # uint8
    conns: list[Connection]
    which: np.ndarray  # int64 index into conns
    log_times: np.ndarray  # uint64 (MCAP's log times)
    starts: np.ndarray  # int64
    sizes: np.ndarray  # int64

    def __len__(self) -> int:
        return int(self.which.shape[0])

    def raw(self, i: int) -> bytes:
        start = int(self.starts[i])
        return self.data[start : start + int(self.sizes[i])].tobytes()


def pack(messages: Sequence[tuple[Connection, int, bytes | memoryview]]) -> ChunkMessages:
    """(connection, log time, raw bytes) tuples as one ChunkMessages (their bytes copied)."""
    conns: list[Connection] = []
    index: dict[int, int] = {}
    which = np.empty(len(messages), dtype=np.int64)
    for i, (conn, _, _) in enumerate(messages):
        k = index.get(id(conn))
        if k is None:
            k = index[id(conn)] = len(conns)
            conns.append(conn)
        which[i] = k
    sizes = np.fromiter((len(m[2]) for m in messages), dtype=np.int64, count=len(messages))
    starts = np.zeros(len(messages), dtype=np.int64)
    np.cumsum(sizes[:-1], out=starts[1:])
    data = np.frombuffer(b"".join(bytes(m[2]) for m in messages), dtype=np.uint8)
    log_times = np.fromiter((m[1] for m in messages), dtype=np.uint64, count=len(messages))
    return ChunkMessages(data, conns, which, log_times, starts, sizes)


def packed(messages: Iterator[tuple[Connection, int, bytes | memoryview]], size: int = PACK
           ) -> Iterator[ChunkMessages]:
    """The messages, `size` at a time."""
    batch: list[tuple[Connection, int, bytes | memoryview]] = []
    for m in messages:
        batch.append(m)
        if len(batch) == size:
            yield pack(batch)
            batch = []
    if batch:
        yield pack(batch)


def _indexed(raw: bytes, index: bytes, chunk: sm.ChunkInfo, channel_map: dict[int, Connection]
             ) -> ChunkMessages | None:
    """The chunk's messages of `channel_map` located through its message index records
    (`index`: all of them, as the file holds them after the chunk), or None unless the index
    lists exactly the message records of the chunk, each where it says with its log time."""
    offsets, times, channels = [], [], []
    pos = 0
    while pos < len(index):
        if pos + _INDEX.size > len(index):
            return None
        op, length, channel, size = _INDEX.unpack_from(index, pos)
        body = pos + 9
        if op != _INDEX_OP or size != length - 6 or size % 16 or body + length > len(index):
            return None
        pairs = np.frombuffer(index, "<u8", size // 8, body + 6).reshape(-1, 2)
        times.append(pairs[:, 0])
        offsets.append(pairs[:, 1])
        channels.append(np.full(pairs.shape[0], channel, dtype=np.int64))
        pos = body + length
    if not offsets:
        return None
    off = np.concatenate(offsets)
    end = len(raw)
    if off.size == 0 or int(off.max()) > end - _HEAD_SIZE:
        return None
    order = np.argsort(off, kind="stable")
    off = off[order].astype(np.int64)
    data = np.frombuffer(raw, dtype=np.uint8)
    heads = data[off[:, None] + np.arange(_HEAD_SIZE)].view(_HEAD).reshape(-1)
    length = heads["length"].astype(np.int64)
    after = off + 9 + length
    if (heads["op"] != _MESSAGE_OP).any() or (heads["length"] < 22).any() or \
            (heads["length"] > end).any() or \
            (heads["channel"] != np.concatenate(channels)[order]).any() or \
            (heads["log_time"] != np.concatenate(times)[order]).any() or \
            (after[:-1] > off[1:]).any() or int(after[-1]) > end:
        return None
    # what lies between the indexed messages must be other records (schemas, channels)
    gaps = np.flatnonzero(np.concatenate(([off[0] > 0], after[:-1] < off[1:],
                                          [after[-1] < end])))
    bounds = np.concatenate(([0], after))
    stops = np.concatenate((off, [end]))
    for g in gaps.tolist():
        pos, stop = int(bounds[g]), int(stops[g])
        while pos < stop:
            if pos + 9 > stop:
                return None
            op, size = _RECORD.unpack_from(raw, pos)
            if op == _MESSAGE_OP:
                return None
            pos += 9 + size
        if pos != stop:
            return None
    log_time = heads["log_time"]  # uint64: log times at or past 2**63 are times too
    earliest, latest = chunk.message_start_time, chunk.message_end_time
    channel = heads["channel"].astype(np.int64)
    ids = np.array(sorted(channel_map), dtype=np.int64)
    keep = np.isin(channel, ids) & (log_time >= earliest) & (log_time <= latest)
    log_time, off, length, channel = log_time[keep], off[keep], length[keep], channel[keep]
    order = np.argsort(log_time, kind="stable")  # rosbags: a stable sort by log time
    conns = [channel_map[int(c)] for c in ids]
    which = np.searchsorted(ids, channel[order])
    return ChunkMessages(data, conns, which, log_time[order], off[order] + _HEAD_SIZE,
                         length[order] - 22)


def _decompressed(chunk: sm.ChunkInfo, bio: Any) -> bytes:
    """The records of `chunk`, decompressed and checked as rosbags does."""
    bio.seek(chunk.chunk_start_offset + 9 + 24)
    crc = _U32.unpack(sm.read_exact(bio, 4))[0]
    bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
    return sm.decompress(sm.read_exact(bio, chunk.compressed_size), chunk.compression,
                         chunk.uncompressed_size, crc)


def _message_index(chunk: sm.ChunkInfo, bio: Any) -> bytes:
    """The message index records that follow `chunk` in the file (b"" if none)."""
    if not chunk.message_index_offsets:
        return b""
    first = min(chunk.message_index_offsets.values())
    stop = chunk.chunk_start_offset + chunk.chunk_length + chunk.message_index_length
    if not chunk.chunk_start_offset + chunk.chunk_length <= first < stop:
        return b""
    bio.seek(first)
    return sm.read_exact(bio, stop - first)


def _storage_chunks(storage: sm.McapReader, conns: Sequence[Connection]
                    ) -> Iterator[ChunkMessages] | None:
    """The chunks of one MCAP storage, in `fast_messages` order, or None if their time
    ranges overlap (the messages must then be merged one by one)."""
    channel_map = {c.id: c for c in conns}
    chunks = [x for x in storage.chunks if any(x.channel_count.get(c, 0) for c in channel_map)]
    for a, b in zip(chunks, chunks[1:], strict=False):
        # heapq.merge breaks ties by chunk offset: in file order, end ≤ start suffices
        if a.message_end_time > b.message_start_time or \
                a.chunk_start_offset >= b.chunk_start_offset:  # (or a chunk listed twice)
            return None
    if any(x.message_start_time > x.message_end_time for x in chunks):
        return None

    def each() -> Iterator[ChunkMessages]:
        for x in chunks:
            index = _message_index(x, storage.bio)
            got = _indexed(_decompressed(x, storage.bio), index, x, channel_map) \
                if index else None
            if got is None:
                got = pack([(m.connection, m.timestamp, m.data)
                            for m in _chunk_messages(x, channel_map, storage.bio)
                            if m.connection is not None])
            if len(got):
                yield got
    return each()


def fast_chunks(reader: Any, conns: Sequence[Connection]) -> Iterator[ChunkMessages]:
    """`fast_messages(reader, conns)`, a chunk (or `PACK` messages) at a time."""
    parts = _parts(reader, conns)
    if parts is None:
        yield from packed(fast_messages(reader, conns))
        return
    for part, mine, connmap in parts:
        chunks = _storage_chunks(part, mine) if isinstance(part, sm.McapReader) and \
            part.chunks else None
        if chunks is None:
            yield from packed((connmap[c.id], t, d) for c, t, d in _storage_messages(part, mine))
            continue
        for got in chunks:
            yield dataclasses.replace(got, conns=[connmap[c.id] for c in got.conns])
