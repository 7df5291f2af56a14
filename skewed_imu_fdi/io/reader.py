"""Reading bags of every supported kind: rosbag2 folders, bare .mcap and .db3 files, ROS 1
.bag files, and bags cut short."""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.interfaces import (
    Connection,
    MessageDefinitionFormat,
)
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..topics import RATES_TOPIC
from ._base import (
    BAG_SUFFIXES,
    IMU_TYPE,
    JOINT_STATE_TYPE,
    TYPESTORE,
    BagError,
    error_line,
    norm_topic,
)
from .cdr import JointStateDecoder, JointStateLayout
from .mcap_fast import PACK, ChunkMessages, fast_chunks, fast_messages, pack, packed
from .messages import RatesBlock, RatesMsg, stamp_to_ns
from .truncated import decode_rates, recover_rates, recover_raw, truncated_mcap_storage

#: metadata.yaml's text fields (rosbag2's), by where they sit
_TEXT_FIELDS = ("compression_format", "compression_mode", "storage_identifier", "ros_distro")
_TOPIC_TEXT_FIELDS = ("name", "type", "serialization_format", "type_description_hash")


def _check_metadata(path: Path, meta_path: Path) -> None:
    """A metadata.yaml value of the wrong type, named (rosbags would fail on it somewhere
    inside, in words that do not say where); YAML that does not parse is left to rosbags."""
    try:
        doc = yaml.safe_load(meta_path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        return
    found: list[tuple[str, Any]] = [(k, info.get(k)) for k in _TEXT_FIELDS]
    found += [(f"relative_file_paths[{i}]", p)
              for i, p in enumerate(_items(info.get("relative_file_paths")))]
    found += [(f"files[{i}].path", f.get("path")) for i, f in enumerate(_items(info.get("files")))
              if isinstance(f, dict)]
    for i, t in enumerate(_items(info.get("topics_with_message_count"))):
        meta = t.get("topic_metadata") if isinstance(t, dict) else None
        if isinstance(meta, dict):
            found += [(f"topics_with_message_count[{i}].topic_metadata.{k}", meta.get(k))
                      for k in _TOPIC_TEXT_FIELDS]
    for where, value in found:
        if value is not None and not isinstance(value, str):
            raise BagError(f"cannot read bag {path}: metadata.yaml: {where} is {value!r}, "
                           "where a string belongs")


def _items(value: Any) -> list[Any]:
    return value if isinstance(value, list) else []


class _Bag:
    """An open bag of any supported kind, with deserializers built only for what is read."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.ros1 = False
        self._stack = ExitStack()
        self._decoders: dict[str, tuple[Typestore, str]] = {}
        try:
            self.readers = self._open()
            # Snapshot: the reader owning each connection is found by identity.
            self.connections: list[Connection] = []
            self._reader_of: dict[int, int] = {}
            for idx, reader in enumerate(self.readers):
                for conn in reader.connections:
                    self.connections.append(conn)
                    self._reader_of[id(conn)] = idx
        except BagError:
            self.close()
            raise
        except Exception as err:
            self.close()
            hint = ""
            if self.path.suffix == ".mcap" and "magic" in str(err).lower():
                hint = " (truncated, or not an MCAP file)"
            raise BagError(f"cannot read bag {self.path}: {error_line(err)}{hint}") from err

    def _open(self) -> list[Any]:
        path = self.path
        if not path.exists():
            raise BagError(f"bag not found: {path}")
        if path.is_dir():
            return self._open_folder(path)
        if path.suffix not in BAG_SUFFIXES:
            raise BagError(
                f"not a bag: {path} (expected a rosbag2 folder, a .mcap file or a ROS 1 .bag)"
            )
        if path.suffix == ".bag":
            self.ros1 = True
            reader: Any = Reader1(path)
        else:
            reader = Reader2(path)
        self._stack.enter_context(reader)
        return [reader]

    def _open_folder(self, path: Path) -> list[Any]:
        meta_path = path / "metadata.yaml"
        if not meta_path.is_file():
            raise BagError(f"not a bag: {path} (a folder without metadata.yaml)")
        _check_metadata(path, meta_path)
        folder = Reader2(path)
        with folder:  # validates metadata.yaml and that the storage files exist
            pass
        info = (yaml.safe_load(meta_path.read_text()) or {})["rosbag2_bagfile_information"]
        compressed = (info.get("compression_mode") or "").lower() not in ("", "none")
        if info.get("storage_identifier") != "mcap" or compressed:
            self._stack.enter_context(folder)
            return [folder]
        readers = []
        for rel in info["relative_file_paths"]:
            reader = Reader2(path / Path(rel).name)
            self._stack.enter_context(reader)
            readers.append(reader)
        return readers

    def close(self) -> None:
        self._stack.close()

    def __enter__(self) -> _Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def topics(self) -> dict[str, str]:
        out: dict[str, set[str]] = {}
        for c in self.connections:
            out.setdefault(c.topic, set()).add(c.msgtype)
        return {t: ",".join(sorted(types)) for t, types in sorted(out.items())}

    def select(self, topic: str, msgtype: str | None = None) -> list[Connection]:
        want = norm_topic(topic)
        conns = [c for c in self.connections if norm_topic(c.topic) == want]
        if not conns:
            there = ", ".join(self.topics()) or "none"
            raise BagError(f"topic {want} not in bag {self.path} (topics: {there})")
        if msgtype is not None:
            wrong = sorted({c.msgtype for c in conns if c.msgtype != msgtype})
            if wrong:
                raise BagError(
                    f"topic {want} in bag {self.path} is {', '.join(wrong)}, expected {msgtype}"
                )
        return conns

    def _by_reader(self, conns: Sequence[Connection]) -> dict[int, list[Connection]]:
        """The connections by the reader (file) that holds them, their decoders checked."""
        for c in conns:
            self._decoder(c)
        by_reader: dict[int, list[Connection]] = {}
        for c in conns:
            by_reader.setdefault(self._reader_of[id(c)], []).append(c)
        return by_reader

    def raw_messages(
        self, conns: Sequence[Connection]
    ) -> Iterator[tuple[Connection, int, bytes | memoryview]]:
        """Undecoded messages of ``conns`` in log time order."""
        if not conns:
            return
        by_reader = self._by_reader(conns)
        gens = [fast_messages(self.readers[i], cs) for i, cs in sorted(by_reader.items())]
        merged = heapq.merge(*gens, key=lambda x: x[1]) if len(gens) > 1 else gens[0]
        try:
            yield from merged
        except Exception as err:
            raise BagError(f"cannot read bag {self.path}: {error_line(err)}") from err

    def raw_chunks(self, conns: Sequence[Connection]) -> Iterator[ChunkMessages]:
        """:meth:`raw_messages`, a chunk (or a few thousand messages) at a time."""
        if not conns:
            return
        by_reader = self._by_reader(conns)
        try:
            if len(by_reader) == 1:
                (i, cs), = by_reader.items()
                yield from fast_chunks(self.readers[i], cs)
            else:  # the files' messages merged one by one
                yield from packed(self.raw_messages(conns))
        except BagError:
            raise
        except Exception as err:
            raise BagError(f"cannot read bag {self.path}: {error_line(err)}") from err

    def decode(self, conn: Connection, raw: bytes | memoryview) -> Any:
        """One message of ``conn``, deserialized by rosbags."""
        store, typename = self._decoder(conn)
        try:
            if self.ros1:
                return store.deserialize_ros1(raw, typename)
            return store.deserialize_cdr(raw, typename)
        except Exception as err:
            raise BagError(f"cannot read bag {self.path}: {error_line(err)}") from err

    def messages(self, conns: Sequence[Connection]) -> Iterator[tuple[Connection, int, Any]]:
        """Deserialized messages of ``conns`` in log time order."""
        for conn, log_ns, raw in self.raw_messages(conns):
            yield conn, log_ns, self.decode(conn, raw)

    def is_jazzy_cdr(self, conn: Connection) -> bool:
        """Whether ``conn`` holds CDR of the ROS 2 Jazzy definition of its type (same RIHS01
        type hash), so that a codec written for that definition may read it."""
        if self.ros1 or conn.msgtype not in TYPESTORE.types:
            return False
        store, typename = self._decoder(conn)
        if store is TYPESTORE:
            return True
        try:
            return store.hash_rihs01(typename) == TYPESTORE.hash_rihs01(typename)
        except Exception:
            return False

    def _decoder(self, conn: Connection) -> tuple[Typestore, str]:
        """The type store that decodes ``conn``: its embedded definition, else the Jazzy one."""
        msgtype = conn.msgtype
        if msgtype in self._decoders:
            return self._decoders[msgtype]
        store: Typestore | None = None
        for c in self.connections:
            if c.msgtype == msgtype and c.msgdef.format != MessageDefinitionFormat.NONE:
                try:
                    store = _store_from_definition(c)
                    break
                except Exception:  # fall back to the Jazzy definitions below
                    continue
        if store is None:
            if self.ros1 or msgtype not in TYPESTORE.types:
                raise BagError(f"cannot decode {msgtype} in bag {self.path}: no usable definition")
            store = TYPESTORE
        self._decoders[msgtype] = (store, msgtype)
        return store, msgtype


def _store_from_definition(conn: Connection) -> Typestore:
    return store_from_text(conn.msgtype, conn.msgdef.format, conn.msgdef.data)


def store_from_text(msgtype: str, fmt: MessageDefinitionFormat, data: str) -> Typestore:
    """A type store with ``msgtype`` from its embedded definition (msg or IDL)."""
    if fmt == MessageDefinitionFormat.MSG:
        typs = get_types_from_msg(data, msgtype)
    else:
        sep = "=" * 80 + "\n"
        typs = {}
        if data.startswith(f"{sep}IDL: "):
            for part in data.split(sep)[1:]:
                typs.update(get_types_from_idl(part.split("\n", 1)[1]))
        else:
            typs.update(get_types_from_idl(data))
    store = get_typestore(Stores.EMPTY)
    store.register(typs)
    if msgtype not in store.types:
        raise BagError(f"definition of {msgtype} does not define it")
    return store


def list_topics(path: Path | str) -> dict[str, str]:
    """Topic name (as stored, usually with a leading '/') to message type."""
    with _Bag(path) as bag:
        return bag.topics()


def count_messages(path: Path | str, topic: str) -> int:
    """Messages on ``topic``, from the bag's index (no message is read)."""
    with _Bag(path) as bag:
        return sum(int(c.msgcount) for c in bag.select(topic))


def read_messages(
    path: Path | str, topics: Iterable[str] | str | None = None
) -> Iterator[tuple[str, int, Any]]:
    """(topic, log_time_ns, message) for ``topics`` (all if None), in log time order."""
    with _Bag(path) as bag:
        if topics is None:
            conns = list(bag.connections)
        else:
            names = [topics] if isinstance(topics, str) else list(topics)
            conns = [c for name in dict.fromkeys(names) for c in bag.select(name)]
        for conn, log_ns, msg in bag.messages(conns):
            yield conn.topic, log_ns, msg


def read_rates(path: Path | str, topic: str = RATES_TOPIC) -> Iterator[RatesMsg]:
    """The sensor_msgs/JointState epochs of ``topic``, in log time order.

    Little-endian CDR of the Jazzy definition is decoded by :class:`JointStateDecoder`,
    everything else by rosbags; the values are the same either way. A bag truncated mid-file
    yields the messages before the break (in file order), then raises :class:`BagTruncated`.
    """
    files = truncated_mcap_storage(Path(path))
    if files is not None:
        yield from recover_rates(Path(path), files, topic)
        return
    with _Bag(path) as bag:
        conns = bag.select(topic, JOINT_STATE_TYPE)
        fast = {id(c) for c in conns if bag.is_jazzy_cdr(c)}
        decode = JointStateDecoder()
        for conn, log_ns, raw in bag.raw_messages(conns):
            got = decode(raw) if id(conn) in fast else None
            yield RatesMsg.of(log_ns, got, None if got is not None else bag.decode(conn, raw))


#: layouts looked for in one chunk before its other messages are decoded one by one
LAYOUTS = 4
#: messages gathered into rows of bytes at a time: a chunk of many is taken in parts, so
#: that the gather's index (8 bytes per byte of message) stays small
GATHER = 4096


def read_rates_blocks(path: Path | str, topic: str = RATES_TOPIC) -> Iterator[RatesBlock]:
    """:func:`read_rates` in blocks: runs of consecutive epochs with the same frame_id and
    names, the same values in the same order. Where the messages of a chunk repeat one
    message's layout byte for byte (`JointStateLayout`, the usual bag), they are decoded
    together; the others one by one, as read_rates decodes them."""
    files = truncated_mcap_storage(Path(path))
    if files is not None:
        yield from _recovered_blocks(Path(path), files, topic)
        return
    with _Bag(path) as bag:
        conns = bag.select(topic, JOINT_STATE_TYPE)
        decode = JointStateDecoder()

        def one(chunk: ChunkMessages, fast: np.ndarray, a: int) -> RatesMsg:
            conn, raw = chunk.conns[int(chunk.which[a])], chunk.raw(a)
            got = decode(raw) if fast[a] else None
            return RatesMsg.of(int(chunk.log_times[a]), got,
                               None if got is not None else bag.decode(conn, raw))

        for chunk in bag.raw_chunks(conns):
            fast = np.array([bag.is_jazzy_cdr(c) for c in chunk.conns])[chunk.which]
            yield from _chunk_blocks(chunk, fast, one)


def _recovered_blocks(path: Path, files: list[Path], topic: str) -> Iterator[RatesBlock]:
    """read_rates_blocks of a bag with a truncated MCAP file: its messages before the break
    packed PACK at a time, every one of them out before BagTruncated (or another error)."""
    decode = JointStateDecoder()

    def one(chunk: ChunkMessages, fast: np.ndarray, a: int) -> RatesMsg:
        return decode_rates(path, decode, int(chunk.log_times[a]), chunk.raw(a))

    batch: list[tuple[Any, int, bytes]] = []
    try:
        for log_ns, raw in recover_raw(path, files, topic):
            batch.append((_RECOVERED, log_ns, raw))
            if len(batch) == PACK:
                yield from _chunk_blocks(pack(batch), np.ones(PACK, dtype=bool), one)
                batch = []
    except BagError:
        if batch:
            yield from _chunk_blocks(pack(batch), np.ones(len(batch), dtype=bool), one)
        raise
    if batch:  # (not reached while recover_raw ends in BagTruncated, as it does)
        yield from _chunk_blocks(pack(batch), np.ones(len(batch), dtype=bool), one)


#: the connection of a truncated bag's recovered messages (one topic, Jazzy CDR)
_RECOVERED = object()


def _chunk_blocks(chunk: ChunkMessages, fast: np.ndarray,
                  one: Callable[[ChunkMessages, np.ndarray, int], RatesMsg]
                  ) -> Iterator[RatesBlock]:
    """The chunk's epochs in blocks: runs of one layout decoded together (`fast`: which
    messages are Jazzy CDR), any other message alone by `one`, as read_rates reads it."""
    group, layouts = _layouts(chunk, fast)
    cuts = np.flatnonzero((group[1:] != group[:-1]) | (group[1:] < 0)) + 1
    for a, b in zip([0, *cuts.tolist()], [*cuts.tolist(), len(chunk)], strict=True):
        g = int(group[a])
        if g < 0:
            yield RatesBlock.of(one(chunk, fast, a))
            continue
        layout = layouts[g]
        for lo in range(a, b, GATHER):
            hi = min(b, lo + GATHER)
            rows = _rows(chunk, np.arange(lo, hi), layout.template.shape[0])
            stamps, velocities = layout.decode(rows)
            yield RatesBlock(stamps, chunk.log_times[lo:hi].copy(), layout.frame_id,
                             layout.names, velocities)


def _rows(chunk: ChunkMessages, idx: np.ndarray, size: int) -> np.ndarray:
    """Messages idx of the chunk (at most GATHER, all `size` bytes long) as rows of bytes."""
    return chunk.data[chunk.starts[idx, None] + np.arange(size)]


def _layouts(chunk: ChunkMessages, fast: np.ndarray
             ) -> tuple[np.ndarray, list[JointStateLayout]]:
    """For each message of the chunk, the index of the layout it has among those found
    (up to LAYOUTS, each taken from the first message left), or -1 (decode it alone)."""
    group = np.full(len(chunk), -1, dtype=np.int64)
    layouts: list[JointStateLayout] = []
    left = np.flatnonzero(fast)
    while left.size and len(layouts) < LAYOUTS:
        first = int(left[0])
        layout = JointStateLayout.of(chunk.raw(first))
        if layout is None:
            left = left[1:]
            continue
        size = layout.template.shape[0]
        same = left[chunk.sizes[left] == size]
        for lo in range(0, same.size, GATHER):  # (the byte offsets: 8 bytes per byte)
            part = same[lo : lo + GATHER]
            group[part[layout.matches(_rows(chunk, part, size))]] = len(layouts)
        layouts.append(layout)
        left = left[group[left] < 0]
    return group, layouts


def read_imu_angular_velocity(
    path: Path | str, topic: str | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and N x 3 angular velocities (rad/s) of a sensor_msgs/Imu topic.

    Works on ROS 1 and ROS 2 bags. Times come from ``header.stamp``, or from the log time where
    the stamp is zero. With ``topic=None`` the bag must hold exactly one Imu topic.
    """
    with _Bag(path) as bag:
        if topic is None:
            imus = sorted(t for t, ty in bag.topics().items() if ty == IMU_TYPE)
            if len(imus) != 1:
                there = ", ".join(imus) if imus else "none"
                raise BagError(
                    f"bag {bag.path} must hold exactly one {IMU_TYPE} topic to pick one, "
                    f"found {there}; name the topic"
                )
            topic = imus[0]
        conns = bag.select(topic, IMU_TYPE)
        times: list[float] = []
        rates: list[tuple[float, float, float]] = []
        for _conn, log_ns, msg in bag.messages(conns):
            ns = stamp_to_ns(msg.header.stamp) or int(log_ns)
            times.append(ns / 1e9)
            w = msg.angular_velocity
            rates.append((float(w.x), float(w.y), float(w.z)))
    return np.array(times, dtype=np.float64), np.array(rates, dtype=np.float64).reshape(-1, 3)
