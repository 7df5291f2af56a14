"""Bag input and output for simulate, replay and record, through `rosbags` only (no rclpy).

Writing: :class:`BagWriter` makes a rosbag2 bag (metadata version 9, MCAP storage) and
serializes messages with the ROS 2 Jazzy type store of `rosbags`. A bag appears at its path
only when it is complete: it is written into a hidden sibling folder and renamed into place on
a clean exit; an exception leaves nothing behind.

Reading: a rosbag2 folder (with ``metadata.yaml``), a bare ``.mcap`` (or ``.db3``) file, or a
ROS 1 ``.bag`` file. Every failure, from a missing path to a corrupt file, is a
:class:`BagError` with a one-line message.

A bag truncated mid-file (a recorder killed, a copy cut short: an MCAP file without its
closing magic) is not refused: :func:`read_rates` then reads it sequentially up to the last
complete record, including the complete records of a cut uncompressed chunk, and raises
:class:`BagTruncated` after the last message it could read, so that the caller keeps what
came before the break. The record framing (opcode, length) is walked here; the record bodies
are parsed by the ``mcap`` library's record classes.

Two things `rosbags` 0.11 does on its own that this module works around:

* Its folder reader matches each topic of ``metadata.yaml`` to the storage's channels by QoS
  as well as by name and type; when they disagree (the mcap Go tool's ``talker`` bag in
  rosbag2's own tests does), it yields no message at all, silently. For an uncompressed MCAP
  folder this module therefore reads the storage files themselves, as rosbag2 does, after
  the folder's metadata has been validated.
* Its high-level ``AnyReader`` parses the embedded definitions of every topic and fails on the
  whole bag if one of them does not parse (service event types, for instance). Here only the
  definitions of the topics actually read are parsed, with the Jazzy store as the fallback.

The two hot message types have specialised little-endian CDR codecs here, because rosbags'
generic (de)serializers dominate replay's time: :func:`decode_joint_state` (used by
:func:`read_rates`) and :func:`encode_imu` (used by :meth:`BagWriter.write_imu`). They
produce exactly what rosbags produces, byte for byte and value for value, and anything they
do not handle (big-endian or other encapsulations, a bag whose definition of the type is not
the Jazzy one, ROS 1 bags, malformed data) goes to rosbags. The bag container stays rosbags':
its MCAP reader yields a raw message in about 4 us, the ``mcap`` library's in 9 to 16 us
(measured on a 20,000-epoch bag).
"""

from __future__ import annotations

import heapq
import os
import shutil
import struct
import sys
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from contextlib import ExitStack
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import numpy as np
import yaml
from rosbags.interfaces import (
    Connection,
    MessageDefinitionFormat,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..topics import RATES_TOPIC

__all__ = [
    "DEFAULT_QOS",
    "IMU_TYPE",
    "JOINT_STATE_TYPE",
    "JointStateDecoder",
    "RATES_TOPIC",
    "TYPESTORE",
    "BagError",
    "BagTruncated",
    "BagWriter",
    "RatesMsg",
    "count_messages",
    "decode_joint_state",
    "diagnostic_array",
    "encode_imu",
    "header",
    "imu",
    "joint_state",
    "list_topics",
    "read_imu_angular_velocity",
    "read_messages",
    "read_rates",
    "stamp_to_ns",
    "time_msg",
]

#: The ROS 2 Jazzy message classes and CDR (de)serializers.
TYPESTORE: Typestore = get_typestore(Stores.ROS2_JAZZY)

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
IMU_TYPE = "sensor_msgs/msg/Imu"
DIAGNOSTIC_ARRAY_TYPE = "diagnostic_msgs/msg/DiagnosticArray"

_INFINITE = QosTime(sec=9223372036, nsec=854775807)

#: What `ros2 bag record` stores for a default publisher: reliable, volatile.
DEFAULT_QOS = Qos(
    history=QosHistory.UNKNOWN,
    depth=0,
    reliability=QosReliability.RELIABLE,
    durability=QosDurability.VOLATILE,
    deadline=_INFINITE,
    lifespan=_INFINITE,
    liveliness=QosLiveliness.AUTOMATIC,
    liveliness_lease_duration=_INFINITE,
    avoid_ros_namespace_conventions=False,
)

_BAG_SUFFIXES = (".mcap", ".db3", ".bag")


class BagError(Exception):
    """A bag cannot be written or read; the message is one human-readable line."""


class BagTruncated(BagError):
    """Raised after the last message of a bag that ends mid-file: what came before was read.

    ``messages`` is how many messages of the topic were read before the break.
    """

    def __init__(self, message: str, messages: int) -> None:
        super().__init__(message)
        self.messages = messages


def _one_line(err: BaseException, limit: int = 300) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _norm_topic(name: str) -> str:
    """Topic names compare with or without their leading slash."""
    return "/" + name.strip().lstrip("/")


# ---------------------------------------------------------------------------------------------
# Message builders
# ---------------------------------------------------------------------------------------------

_T = TYPESTORE.types
_Time = _T["builtin_interfaces/msg/Time"]
_Header = _T["std_msgs/msg/Header"]
_JointState = _T[JOINT_STATE_TYPE]
_Imu = _T[IMU_TYPE]
_Quaternion = _T["geometry_msgs/msg/Quaternion"]
_Vector3 = _T["geometry_msgs/msg/Vector3"]
_DiagnosticArray = _T[DIAGNOSTIC_ARRAY_TYPE]
_DiagnosticStatus = _T["diagnostic_msgs/msg/DiagnosticStatus"]
_KeyValue = _T["diagnostic_msgs/msg/KeyValue"]

_NOT_PROVIDED = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])  # REP 145


def time_msg(stamp_ns: int) -> Any:
    """builtin_interfaces/Time from integer nanoseconds since the epoch."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise BagError(f"negative stamp {stamp_ns} ns")
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return _Time(sec=sec, nanosec=nanosec)


def stamp_to_ns(stamp: Any) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time (or a ROS 1 time)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header(stamp_ns: int, frame_id: str) -> Any:
    """std_msgs/Header."""
    return _Header(stamp=time_msg(stamp_ns), frame_id=str(frame_id))


def joint_state(
    stamp_ns: int, frame_id: str, names: Sequence[str], velocities: Sequence[float] | np.ndarray
) -> Any:
    """sensor_msgs/JointState carrying one rate per sensor in ``velocity`` (the rates topic)."""
    vel = np.array(velocities, dtype=np.float64).reshape(-1)
    names = [str(x) for x in names]
    if len(names) != vel.size:
        raise BagError(f"{len(names)} names but {vel.size} velocities")
    empty = np.zeros(0, dtype=np.float64)
    return _JointState(
        header=header(stamp_ns, frame_id), name=names, position=empty, velocity=vel, effort=empty
    )


def imu(
    stamp_ns: int,
    frame_id: str,
    angular_velocity: Sequence[float] | np.ndarray,
    covariance: Sequence[float] | np.ndarray,
) -> Any:
    """sensor_msgs/Imu with a body rate only (orientation and acceleration: REP 145 unknown)."""
    w = np.array(angular_velocity, dtype=np.float64).reshape(-1)
    cov = np.array(covariance, dtype=np.float64).reshape(-1)
    if w.size != 3:
        raise BagError(f"angular_velocity needs 3 values, got {w.size}")
    if cov.size != 9:
        raise BagError(f"angular_velocity_covariance needs 9 values (3x3), got {cov.size}")
    return _Imu(
        header=header(stamp_ns, frame_id),
        orientation=_Quaternion(x=0.0, y=0.0, z=0.0, w=0.0),
        orientation_covariance=_NOT_PROVIDED.copy(),
        angular_velocity=_Vector3(x=float(w[0]), y=float(w[1]), z=float(w[2])),
        angular_velocity_covariance=cov,
        linear_acceleration=_Vector3(x=0.0, y=0.0, z=0.0),
        linear_acceleration_covariance=_NOT_PROVIDED.copy(),
    )


Status = tuple[int, str, str, str, Sequence[tuple[str, str]]]


def diagnostic_array(stamp_ns: int, statuses: Iterable[Status]) -> Any:
    """diagnostic_msgs/DiagnosticArray from (level, name, message, hardware_id, [(key, value)]).

    ``level`` is the DiagnosticStatus byte (OK 0, WARN 1, ERROR 2, STALE 3); rosbags holds it
    as a Python int.
    """
    out = []
    for level, name, message, hardware_id, values in statuses:
        if isinstance(level, bool) or not isinstance(level, int | np.integer):
            raise BagError(f"diagnostic level must be an int, got {level!r}")
        if not 0 <= int(level) <= 255:
            raise BagError(f"diagnostic level {level} does not fit in a byte")
        out.append(
            _DiagnosticStatus(
                level=int(level),
                name=str(name),
                message=str(message),
                hardware_id=str(hardware_id),
                values=[_KeyValue(key=str(k), value=str(v)) for k, v in values],
            )
        )
    return _DiagnosticArray(header=header(stamp_ns, ""), status=out)


# ---------------------------------------------------------------------------------------------
# Specialised CDR codecs of sensor_msgs/JointState (decode) and sensor_msgs/Imu (encode)
# ---------------------------------------------------------------------------------------------
#
# CDR (XCDR1, what rosbags and rmw write): a 4-byte encapsulation header (00 01 = little
# endian, 00 00 = big endian, two option bytes), then the fields, each aligned to its own size
# relative to the byte after the header. Strings are a uint32 length that counts a trailing
# NUL, the UTF-8 bytes and the NUL. Sequences are a uint32 count, then (float64 only if the
# count is non-zero, as rosbags and Fast CDR do) padding to 8, then the elements.

_CDR_LE = b"\x00\x01"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")  # header.stamp.sec, .nanosec
_IMU_HEAD = struct.Struct("<BBxxiII")  # encapsulation, stamp, len(frame_id) + 1
_IMU_BODY = struct.Struct("<37d")  # orientation .. linear_acceleration_covariance
_IMU_BEFORE_RATE = (0.0, 0.0, 0.0, 0.0, -1.0) + (0.0,) * 8  # orientation (0,0,0,0), REP 145
_IMU_AFTER_COV = (0.0, 0.0, 0.0, -1.0) + (0.0,) * 8  # linear_acceleration, REP 145
_FAST_CODECS = sys.byteorder == "little"  # rosbags serializes in native order


def _joint_state_head(b: bytes) -> tuple[str, tuple[str, ...], int] | None:
    """frame_id, names and the offset after ``name[]``, or None (see decode_joint_state)."""
    n = len(b)
    if n < 16:
        return None
    unpack_u32 = _U32.unpack_from
    (size,) = unpack_u32(b, 12)
    end = 16 + size
    if size < 1 or end > n or b[end - 1]:
        return None
    try:
        frame_id = b[16 : end - 1].decode()
        i = (end + 3) & -4  # offsets from the buffer start: 4-alignment is the same
        if i + 4 > n:
            return None
        (count,) = unpack_u32(b, i)
        i += 4
        names = []
        for _ in range(count):
            i = (i + 3) & -4
            if i + 4 > n:
                return None
            (size,) = unpack_u32(b, i)
            end = i + 4 + size
            if size < 1 or end > n or b[end - 1]:
                return None
            names.append(b[i + 4 : end - 1].decode())
            i = end
    except UnicodeDecodeError:
        return None
    return frame_id, tuple(names), i


class JointStateDecoder:
    """Decode little-endian CDR sensor_msgs/JointState of the Jazzy definition, fast.

    Calling it returns (stamp ns, frame_id, names, velocities), or None for anything else
    (another encapsulation, a truncated or malformed message, invalid UTF-8): the caller then
    asks rosbags, which decodes it or says what is wrong. Whatever this accepts, rosbags'
    ``deserialize_cdr`` accepts with the same values.

    Consecutive messages of one topic usually repeat frame_id and names byte for byte; the
    decoder keeps the bytes from frame_id's length to the end of ``name[]`` of the last
    message and parses that part again only when it changes.
    """

    __slots__ = ("_frame_id", "_names", "_prefix", "_end")

    def __init__(self) -> None:
        self._prefix = b""
        self._frame_id = ""
        self._names: tuple[str, ...] = ()
        self._end = 0

    def __call__(self, raw: bytes | memoryview) -> tuple[int, str, list[str], np.ndarray] | None:
        b = raw if isinstance(raw, bytes) else bytes(raw)
        if b[:2] != _CDR_LE:
            return None
        if self._prefix and b.startswith(self._prefix, 12):
            frame_id, names, i = self._frame_id, self._names, self._end
        else:
            head = _joint_state_head(b)
            if head is None:
                return None
            frame_id, names, i = head
            self._prefix, self._frame_id, self._names, self._end = b[12:i], frame_id, names, i
        n = len(b)
        unpack_u32 = _U32.unpack_from
        velocity_at = velocity_count = 0
        for field in range(3):  # position, velocity, effort
            i = (i + 3) & -4
            if i + 4 > n:
                return None
            (count,) = unpack_u32(b, i)
            i += 4
            if count:
                i = ((i + 3) & -8) + 4  # 8-alignment after the header: i - 4 a multiple of 8
                if i + 8 * count > n:
                    return None
                if field == 1:
                    velocity_at, velocity_count = i, count
                i += 8 * count
        if i + 3 < n:  # rosbags' own check: at most 3 bytes of padding may follow
            return None
        sec, nanosec = _STAMP.unpack_from(b, 4)
        velocities = np.frombuffer(b, "<f8", velocity_count, velocity_at).astype(np.float64)
        return sec * 1_000_000_000 + nanosec, frame_id, list(names), velocities


def decode_joint_state(
    raw: bytes | memoryview,
) -> tuple[int, str, list[str], np.ndarray] | None:
    """One message through a fresh :class:`JointStateDecoder` (no state kept)."""
    return JointStateDecoder()(raw)


def encode_imu(
    stamp_ns: int,
    frame_id: str,
    angular_velocity: Sequence[float] | np.ndarray,
    covariance: Sequence[float] | np.ndarray,
) -> bytes:
    """Little-endian CDR of :func:`imu`'s message: the bytes rosbags' ``serialize_cdr`` makes.

    The layout is fixed apart from the frame_id: header, padding to 8, then 37 float64
    (orientation 4, its covariance 9, angular_velocity 3 and covariance 9, linear_acceleration
    3 and covariance 9).
    """
    w = np.asarray(angular_velocity, dtype=np.float64).reshape(-1)
    cov = np.asarray(covariance, dtype=np.float64).reshape(-1)
    if w.size != 3:
        raise BagError(f"angular_velocity needs 3 values, got {w.size}")
    if cov.size != 9:
        raise BagError(f"angular_velocity_covariance needs 9 values (3x3), got {cov.size}")
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise BagError(f"negative stamp {stamp_ns} ns")
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    try:
        text = str(frame_id).encode()
        head = _IMU_HEAD.pack(0, 1, sec, nanosec, len(text) + 1)
    except (UnicodeError, struct.error) as err:
        raise BagError(f"cannot serialize {IMU_TYPE}: {_one_line(err)}") from err
    pad = b"\x00" * (((len(text) + 13 + 7) & -8) - len(text) - 12)  # NUL, then to 8
    body = _IMU_BODY.pack(*_IMU_BEFORE_RATE, *w.tolist(), *cov.tolist(), *_IMU_AFTER_COV)
    return b"".join((head, text, pad, body))


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------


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
            raise BagError(f"cannot create bag {self.path}: {_one_line(err)}") from err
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
            raise BagError(f"cannot finish bag {self.path}: {_one_line(err)}") from err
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
        topic = _norm_topic(name)
        if topic in self._connections:
            raise BagError(f"topic {topic} added twice")
        if msgtype not in TYPESTORE.types:
            raise BagError(f"unknown message type {msgtype!r} (not in the ROS 2 Jazzy type store)")
        try:
            profiles = parse_qos(qos) if qos else [DEFAULT_QOS]
        except Exception as err:
            raise BagError(f"bad QoS profile for {topic}: {_one_line(err)}") from err
        self._connections[topic] = writer.add_connection(
            topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=profiles
        )

    def _connection(self, topic: str) -> Connection:
        self._open_writer()
        try:
            return self._connections[_norm_topic(topic)]
        except KeyError:
            raise BagError(f"topic {_norm_topic(topic)} was not added to {self.path}") from None

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialize ``msg`` (a rosbags message object) and write it with log time ``stamp_ns``."""
        conn = self._connection(topic)
        msgtype = getattr(msg, "__msgtype__", None)
        if msgtype != conn.msgtype:
            raise BagError(f"topic {conn.topic} takes {conn.msgtype}, got {msgtype or type(msg)}")
        try:
            data = TYPESTORE.serialize_cdr(msg, conn.msgtype)
        except Exception as err:
            raise BagError(f"cannot serialize {conn.msgtype}: {_one_line(err)}") from err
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
        if not _FAST_CODECS:
            self.write(topic, stamp_ns, imu(stamp_ns, frame_id, angular_velocity, covariance))
            return
        self._write(conn, stamp_ns, encode_imu(stamp_ns, frame_id, angular_velocity, covariance))

    def write_raw(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write an already CDR-serialized message."""
        self._write(self._connection(topic), stamp_ns, data)

    def _write(self, conn: Connection, stamp_ns: int, data: bytes | memoryview) -> None:
        stamp_ns = int(stamp_ns)
        if stamp_ns < 0:
            raise BagError(f"negative log time {stamp_ns} ns")
        self._open_writer().write(conn, stamp_ns, data)


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------


class RatesMsg(NamedTuple):
    """One epoch of ``imu_array/rates``."""

    stamp_ns: int  # header.stamp
    log_time_ns: int  # time the message was recorded
    frame_id: str
    names: list[str]
    velocities: np.ndarray  # float64, rad/s, in the order of names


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
            raise BagError(f"cannot read bag {self.path}: {_one_line(err)}{hint}") from err

    def _open(self) -> list[Any]:
        path = self.path
        if not path.exists():
            raise BagError(f"bag not found: {path}")
        if path.is_dir():
            return self._open_folder(path)
        if path.suffix not in _BAG_SUFFIXES:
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
        want = _norm_topic(topic)
        conns = [c for c in self.connections if _norm_topic(c.topic) == want]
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

    def raw_messages(
        self, conns: Sequence[Connection]
    ) -> Iterator[tuple[Connection, int, bytes | memoryview]]:
        """Undecoded messages of ``conns`` in log time order."""
        if not conns:
            return
        for c in conns:
            self._decoder(c)
        by_reader: dict[int, list[Connection]] = {}
        for c in conns:
            by_reader.setdefault(self._reader_of[id(c)], []).append(c)
        gens = [self.readers[i].messages(connections=cs) for i, cs in sorted(by_reader.items())]
        merged = heapq.merge(*gens, key=lambda x: x[1]) if len(gens) > 1 else gens[0]
        try:
            yield from merged
        except Exception as err:
            raise BagError(f"cannot read bag {self.path}: {_one_line(err)}") from err

    def decode(self, conn: Connection, raw: bytes | memoryview) -> Any:
        """One message of ``conn``, deserialized by rosbags."""
        store, typename = self._decoder(conn)
        try:
            if self.ros1:
                return store.deserialize_ros1(raw, typename)
            return store.deserialize_cdr(raw, typename)
        except Exception as err:
            raise BagError(f"cannot read bag {self.path}: {_one_line(err)}") from err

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
    return _store_from_text(conn.msgtype, conn.msgdef.format, conn.msgdef.data)


def _store_from_text(msgtype: str, fmt: MessageDefinitionFormat, data: str) -> Typestore:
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
    files = _truncated_mcap_storage(Path(path))
    if files is not None:
        yield from _recover_rates(Path(path), files, topic)
        return
    with _Bag(path) as bag:
        conns = bag.select(topic, JOINT_STATE_TYPE)
        fast = {id(c) for c in conns if bag.is_jazzy_cdr(c)}
        decode = JointStateDecoder()
        for conn, log_ns, raw in bag.raw_messages(conns):
            got = decode(raw) if id(conn) in fast else None
            if got is not None:
                yield RatesMsg(got[0], int(log_ns), got[1], got[2], got[3])
                continue
            msg = bag.decode(conn, raw)
            yield RatesMsg(
                stamp_ns=stamp_to_ns(msg.header.stamp),
                log_time_ns=int(log_ns),
                frame_id=str(msg.header.frame_id),
                names=[str(x) for x in msg.name],
                velocities=np.array(msg.velocity, dtype=np.float64),
            )


# ---------------------------------------------------------------------------------------------
# Truncated MCAP files
# ---------------------------------------------------------------------------------------------

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD = struct.Struct("<BQ")  # opcode, body length
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x0F


def _is_truncated_mcap(path: Path) -> bool:
    """An MCAP file (opening magic) that lacks its closing magic."""
    try:
        with path.open("rb") as f:
            if f.read(8) != _MCAP_MAGIC:
                return False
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
            if f.read(8) != _MCAP_MAGIC:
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
                if got is None:
                    try:
                        msg = TYPESTORE.deserialize_cdr(raw, JOINT_STATE_TYPE)
                    except Exception as err:
                        raise BagError(f"cannot read bag {path}: {_one_line(err)}") from err
                    got = (stamp_to_ns(msg.header.stamp), str(msg.header.frame_id),
                           [str(x) for x in msg.name], np.array(msg.velocity, dtype=np.float64))
                count += 1
                yield RatesMsg(got[0], int(log_ns), got[1], got[2], got[3])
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
