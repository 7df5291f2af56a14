"""Specialised little-endian CDR codecs of the hot message types: sensor_msgs/JointState
(decode), sensor_msgs/Imu and diagnostic_msgs/DiagnosticArray (encode), byte for byte what
rosbags makes."""

from __future__ import annotations

import struct
import sys
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..core.status import OK, STALE, Status
from ._base import IMU_TYPE, BagError, error_line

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
FAST_CODECS = sys.byteorder == "little"  # rosbags serializes in native order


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


def _sequences(b: bytes, i: int) -> list[tuple[int, int]] | None:
    """(offset, count) of JointState's position[], velocity[] and effort[] when ``name[]``
    ends at `i`, or None if they do not fit `b` exactly (see decode_joint_state)."""
    n = len(b)
    unpack_u32 = _U32.unpack_from
    fields = []
    for _ in range(3):  # position, velocity, effort
        i = (i + 3) & -4
        if i + 4 > n:
            return None
        (count,) = unpack_u32(b, i)
        i += 4
        if count:
            i = ((i + 3) & -8) + 4  # 8-alignment after the header: i - 4 a multiple of 8
            if i + 8 * count > n:
                return None
        fields.append((i, count))
        i += 8 * count
    if i + 3 < n:  # rosbags' own check: at most 3 bytes of padding may follow
        return None
    return fields


class JointStateLayout(NamedTuple):
    """Where the values sit in messages that repeat one JointState's every other byte:
    same size, encapsulation, frame_id, names and sequence counts (and padding)."""

    template: np.ndarray  # uint8: the message the layout was taken from
    fixed: np.ndarray  # bool per byte: the bytes all messages of the layout share
    frame_id: str
    names: list[str]
    velocity_at: int
    velocity_count: int

    @classmethod
    def of(cls, raw: bytes) -> JointStateLayout | None:
        """The layout of one message, or None where the decoder would refuse it."""
        if raw[:2] != _CDR_LE:
            return None
        head = _joint_state_head(raw)
        fields = None if head is None else _sequences(raw, head[2])
        if head is None or fields is None:
            return None
        fixed = np.ones(len(raw), dtype=bool)
        fixed[4:12] = False  # header.stamp
        for at, count in fields:
            fixed[at : at + 8 * count] = False
        return cls(np.frombuffer(raw, dtype=np.uint8), fixed, head[0], list(head[1]),
                   *fields[1])

    def matches(self, rows: np.ndarray) -> np.ndarray:
        """Which rows (messages of the template's size, B × size uint8) have this layout."""
        return (rows[:, self.fixed] == self.template[self.fixed]).all(axis=1)

    def decode(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (ns, int64) and velocities (B × count) of rows of this layout: the values
        :class:`JointStateDecoder` gives one message at a time."""
        stamp = np.ascontiguousarray(rows[:, 4:12])
        sec = stamp[:, :4].copy().view("<i4").reshape(-1).astype(np.int64)
        nanosec = stamp[:, 4:].copy().view("<u4").reshape(-1).astype(np.int64)
        at, k = self.velocity_at, self.velocity_count
        velocities = np.ascontiguousarray(rows[:, at : at + 8 * k]).view("<f8") if k else \
            np.empty((rows.shape[0], 0))
        return sec * 1_000_000_000 + nanosec, velocities.astype(np.float64)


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

    __slots__ = ("_frame_id", "_names", "_prefix", "_end", "extra")

    def __init__(self) -> None:
        #: the last message's position[] and effort[] lengths (which the FDI does not read)
        self.extra = (0, 0)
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
        fields = _sequences(b, i)
        if fields is None:
            return None
        velocity_at, velocity_count = fields[1]
        self.extra = (fields[0][1], fields[2][1])
        sec, nanosec = _STAMP.unpack_from(b, 4)
        velocities = np.frombuffer(b, "<f8", velocity_count, velocity_at).astype(np.float64)
        return sec * 1_000_000_000 + nanosec, frame_id, list(names), velocities


def decode_joint_state(
    raw: bytes | memoryview,
) -> tuple[int, str, list[str], np.ndarray] | None:
    """One message through a fresh :class:`JointStateDecoder` (no state kept)."""
    return JointStateDecoder()(raw)


def encode_imu_rows(stamps_ns: np.ndarray, frame_id: str, angular_velocities: np.ndarray,
                    covariances: np.ndarray) -> np.ndarray:
    """:func:`encode_imu` of many messages at once (stamps B, rates B × 3, covariances
    B × 9 or B × 3 × 3, or one 3 × 3 for all): the same bytes, message i in row i of one
    B × size uint8 array."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    B = stamps.size
    try:
        w = np.asarray(angular_velocities, dtype=np.float64).reshape(B, 3)
        cov = np.broadcast_to(np.asarray(covariances, dtype=np.float64).reshape(-1, 9),
                              (B, 9))
    except ValueError as err:
        raise BagError(f"cannot serialize {IMU_TYPE}: {B} stamps, rates of shape "
                       f"{np.shape(angular_velocities)}, covariances of shape "
                       f"{np.shape(covariances)}") from err
    if B and int(stamps.min()) < 0:
        raise BagError(f"negative stamp {int(stamps.min())} ns")
    try:
        text = str(frame_id).encode()
    except UnicodeError as err:
        raise BagError(f"cannot serialize {IMU_TYPE}: {error_line(err)}") from err
    body_at = 4 + ((len(text) + 20) & -8)  # where encode_imu's body starts
    size = body_at + _IMU_BODY.size
    buf = np.zeros((B, size), dtype=np.uint8)
    buf[:, 1] = 1  # little-endian CDR
    sec, nanosec = np.divmod(stamps, 1_000_000_000)
    if B and int(sec.max()) > 2**31 - 1:  # header.stamp.sec is an int32
        raise BagError(f"cannot serialize {IMU_TYPE}: stamp {int(stamps.max())} ns is past "
                       "what int32 seconds hold")
    buf[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(B, 4)
    buf[:, 8:12] = nanosec.astype("<u4").view(np.uint8).reshape(B, 4)
    buf[:, 12:16] = np.frombuffer(np.uint32(len(text) + 1).astype("<u4").tobytes(), np.uint8)
    buf[:, 16 : 16 + len(text)] = np.frombuffer(text, dtype=np.uint8)
    body = np.empty((B, 37), dtype="<f8")
    body[:, :13] = _IMU_BEFORE_RATE
    body[:, 13:16] = w
    body[:, 16:25] = cov
    body[:, 25:] = _IMU_AFTER_COV
    buf[:, body_at:] = body.view(np.uint8).reshape(B, -1)
    return buf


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
        raise BagError(f"cannot serialize {IMU_TYPE}: {error_line(err)}") from err
    pad = b"\x00" * (((len(text) + 13 + 7) & -8) - len(text) - 12)  # NUL, then to 8
    body = _IMU_BODY.pack(*_IMU_BEFORE_RATE, *w.tolist(), *cov.tolist(), *_IMU_AFTER_COV)
    return b"".join((head, text, pad, body))


#: CDR strings (length, UTF-8, NUL) of the diagnostics' texts seen, at most _STRINGS_KEPT
_STRINGS: dict[str, bytes] = {}
_STRINGS_KEPT = 1 << 16
_PADS = (b"", b"\x00", b"\x00\x00", b"\x00\x00\x00")


def encode_diagnostic_array(stamp_ns: int, statuses: Sequence[Status]) -> bytes:
    """Little-endian CDR of ``diagnostic_array(stamp_ns, statuses)``: the bytes rosbags'
    ``serialize_cdr`` makes (header with an empty frame_id, then the statuses), several
    times faster than building the message."""
    buf = bytearray(_CDR_LE + b"\x00\x00")
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    buf += _STAMP.pack(sec, nanosec)
    buf += b"\x01\x00\x00\x00\x00"  # frame_id "": length 1, NUL
    pack = _U32.pack
    known = _STRINGS if len(_STRINGS) < _STRINGS_KEPT else {}

    def string(text: str) -> None:
        pad = -(len(buf) - 4) % 4  # offsets count from after the encapsulation header
        if pad:
            buf.extend(_PADS[pad])
        enc = known.get(text)
        if enc is None:  # the names, keys and most values repeat from message to message
            raw = text.encode()
            enc = known[text] = pack(len(raw) + 1) + raw + b"\x00"
        buf.extend(enc)

    def count(n: int) -> None:
        pad = -(len(buf) - 4) % 4
        if pad:
            buf.extend(b"\x00" * pad)
        buf.extend(pack(n))

    count(len(statuses))
    for level, name, message, hardware_id, values in statuses:
        if not OK <= level <= STALE:
            raise BagError(f"diagnostic level {level} is not OK, WARN, ERROR or STALE (0-3)")
        buf.append(level)
        string(name)
        string(message)
        string(hardware_id)
        count(len(values))
        for key, value in values:
            string(key)
            string(value)
    return bytes(buf)
