"""A faster message source for rosbags' MCAP storage: the same messages in the same order as
`rosbags.rosbag2.Reader.messages`, with each decompressed chunk's records parsed by
`struct.unpack_from` over its bytes instead of a `BytesIO` read per field (rosbags'
`storage_mcap.msgsrc`, about 40 % of replay's time without compensation).

It reads rosbags' own index of the file (its chunks, channels and connections) and uses its
decompression and checks; a chunk whose records do not parse cleanly is handed back to
rosbags' `msgsrc` whole, and a bag this does not cover (per-message compression, a SQLite
storage, an MCAP file without chunk indexes) is read by rosbags as before
(`fast_messages`).
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Iterator, Sequence
from typing import Any

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader
from rosbags.rosbag2 import storage_mcap as sm
from rosbags.rosbag2.reader import DirectoryReader

_U32 = struct.Struct("<I")
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MESSAGE_OP = 0x05


def _chunk_messages(chunk: sm.ChunkInfo, channel_map: dict[int, Connection], bio: Any
                    ) -> Iterator[sm.Msg]:
    """`storage_mcap.msgsrc(chunk, channel_map, ...)` over the chunk's whole time range."""
    yield sm.Msg(chunk.message_start_time, 0, None, None)
    bio.seek(chunk.chunk_start_offset + 9 + 24)
    crc = _U32.unpack(sm.read_exact(bio, 4))[0]
    bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
    raw = sm.decompress(sm.read_exact(bio, chunk.compressed_size), chunk.compression,
                        chunk.uncompressed_size, crc)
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


def fast_messages(reader: Any, conns: Sequence[Connection]
                  ) -> Iterator[tuple[Connection, int, bytes]]:
    """`reader.messages(connections=conns)` (an open rosbags rosbag2 Reader): the same
    (connection, log time, raw bytes) in the same order, MCAP chunks parsed faster."""
    if not isinstance(reader, Reader) or not conns:
        yield from reader.messages(connections=conns)
        return
    storage = reader.storage
    if isinstance(storage, sm.McapReader):
        yield from _storage_messages(storage, conns)
        return
    if not isinstance(storage, DirectoryReader) or \
            storage.metadata.compression_mode == "message":
        yield from reader.messages(connections=conns)
        return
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
            for conn, timestamp, data in _storage_messages(part, mine):
                yield connmap[conn.id], timestamp, data
