"""Message builders (rosbags objects of the Jazzy types) and the epochs of the rates topic."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np

from ..core.status import OK, STALE, Status
from ._base import DIAGNOSTIC_ARRAY_TYPE, IMU_TYPE, JOINT_STATE_TYPE, TYPESTORE, BagError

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


def diagnostic_array(stamp_ns: int, statuses: Iterable[Status]) -> Any:
    """diagnostic_msgs/DiagnosticArray from :class:`Status` records (or tuples of the same
    fields). ``level`` is the DiagnosticStatus byte; rosbags holds it as a Python int.
    """
    out = []
    for level, name, message, hardware_id, values in statuses:
        if isinstance(level, bool) or not isinstance(level, int | np.integer):
            raise BagError(f"diagnostic level must be an int, got {level!r}")
        if not OK <= int(level) <= STALE:
            raise BagError(f"diagnostic level {level} is not OK, WARN, ERROR or STALE (0-3)")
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


class RatesMsg(NamedTuple):
    """One epoch of ``imu_array/rates``."""

    stamp_ns: int  # header.stamp
    log_time_ns: int  # time the message was recorded
    frame_id: str
    names: list[str]
    velocities: np.ndarray  # float64, rad/s, in the order of names

    @classmethod
    def of(cls, log_time_ns: int, decoded: tuple[int, str, list[str], np.ndarray] | None,
           message: Any = None) -> RatesMsg:
        """From the fast decoder's tuple, or else from a rosbags JointState message (what
        the decoder leaves to rosbags): the same values either way."""
        if decoded is not None:
            return cls(decoded[0], int(log_time_ns), decoded[1], decoded[2], decoded[3])
        return cls(stamp_to_ns(message.header.stamp), int(log_time_ns),
                   str(message.header.frame_id), [str(x) for x in message.name],
                   np.array(message.velocity, dtype=np.float64))


class RatesBlock(NamedTuple):
    """Consecutive epochs of ``imu_array/rates`` with the same frame_id and names."""

    stamps_ns: np.ndarray  # int64, header.stamp
    log_times_ns: np.ndarray  # uint64
    frame_id: str
    names: list[str]
    velocities: np.ndarray  # float64, epochs × len(names) (or rows of other lengths)

    @classmethod
    def of(cls, m: RatesMsg) -> RatesBlock:
        """One message as a block."""
        return cls(np.array([m.stamp_ns], dtype=np.int64),
                   np.array([m.log_time_ns], dtype=np.uint64), m.frame_id, m.names,
                   m.velocities.reshape(1, -1))
