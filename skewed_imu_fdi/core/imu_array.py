"""Arrays of ordinary 3-axis IMUs (DESIGN.md, 'Arrays of ordinary IMUs'): the geometry their
mounting gives, and the common epochs their unsynchronised samples are interpolated to.

Geometry. IMU i's frame has the orientation q_i in the body frame (x, y, z, w: the rotation
R_i that takes a vector from IMU coordinates to body coordinates, REP 103 axes in both). Its
gyro reads ω_imu = R_iᵀ ω_body, so its three channels NAME/x, NAME/y, NAME/z are three rows
of H, the columns of R_i, and they form one fault group (`sensor_groups`): an IMU fails as a
unit more often than one of its axes does.

Epochs (the pairing rule). The IMUs are not synchronised: their rates differ, their stamps
jitter and they drop samples. Pairing nearest samples would leak ω̇·Δt into parity (2.5 ms ×
0.2 rad/s² = 5e-4 rad/s, several σ of a good gyro), so every IMU is linearly interpolated to
common epochs t_j = j / rate_hz (stamp time, integer nanoseconds): linear interpolation
leaves ω̈Δt²/8, negligible. An IMU gives a reading at t_j only when two of its samples
bracket t_j at most `max_sample_gap` apart (or one sample is stamped exactly t_j); it is never
extrapolated, so a dropped sample or a dead IMU gives NaN (a missing reading, which the FDI
counts and, after its timeout, excludes). An epoch goes out once every IMU has a sample at
or after t_j, or at the latest `max_latency` after t_j in the stamps (how far they have
come: below; a late IMU then reads NaN). An IMU that cannot bracket t_j and was missing
from the last DEAD_EPOCHS epochs (or never sent anything) is dead and not waited for: it
delays the others by max_latency for those few epochs only. Epochs no IMU can give are
skipped.

The first epoch is the first that every IMU can give, once each has sent a sample (drivers
start at different times); an IMU still silent `start_wait` after the first sample is left
out (NaN) instead. Each IMU's stamps must increase by at most `max_sample_gap`; a sample
that does not (at or before its IMU's last one, or too far ahead to interpolate across) is
held out, and becomes
the IMU's new time base only if the IMU's next sample follows it: a single stray stamp
changes nothing, a clock that steps (ahead or back) is followed after one sample. How far
the stamps have come is, with three IMUs or more, the second furthest IMU's stamp, so that
one IMU whose clock runs ahead cannot make the others late (its own readings, taken at
other times, then disagree with the others' in parity, and the FDI excludes it).
"""

from __future__ import annotations

import math
import operator
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .config import ConfigError

#: the axis suffixes of an IMU's channels, in the order of its frame's axes
AXES = ("x", "y", "z")
#: an IMU missing from this many epochs in a row is not waited for any more (until it
#: gives a sample): a dead IMU must not delay the others by max_latency at every epoch, but
#: after a pause of every IMU, the first to resume must not make the others look dead
DEAD_EPOCHS = 3
#: samples an IMU keeps at most (one whose clock runs far ahead of the others')
MAX_SAMPLES = 4096
#: samples taken without the consensus of the stamps moving, after which the IMU furthest
#: ahead alone sets the pace (the others have stopped)
STALL_SAMPLES = 200
#: a quaternion's norm may differ from 1 by this much (rounded entries, as in 0.7071); it
#: is normalised
QUATERNION_TOLERANCE = 1e-3


def rotation(q: Sequence[float]) -> np.ndarray:
    """The rotation matrix of the unit quaternion q = (x, y, z, w): R v rotates v."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


#: the forms imu_orientations may take (orientation_format) and their values per IMU
ORIENTATION_FORMATS = {"quaternion_xyzw": 4, "quaternion_wxyz": 4, "rpy": 3}


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's roll-pitch-yaw (radians; fixed axes x, then y, then z: R = Rz Ry Rx) as the
    quaternion x, y, z, w."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def _quaternions(flat: np.ndarray, k: int, form: str) -> np.ndarray:
    """imu_orientations in `form` as k quaternions x, y, z, w (not yet normalised)."""
    if form == "rpy":
        return np.array([rpy_quaternion(*v) for v in flat.reshape(k, 3)])
    q = flat.reshape(k, 4)
    return q[:, [1, 2, 3, 0]] if form == "quaternion_wxyz" else q


@dataclass(frozen=True)
class ImuArrayGeometry:
    """The array k IMUs make: channel ids, axes (rows of H) and fault groups, 3 per IMU;
    and each IMU's stated orientation (quaternion x, y, z, w) for the mounting check."""

    imu_names: tuple[str, ...]
    sensor_ids: tuple[str, ...]
    H: np.ndarray
    sensor_groups: tuple[str, ...]
    quaternions: np.ndarray | None = None

    @classmethod
    def from_parameters(cls, imu_names: Sequence[str], imu_orientations: Sequence[float],
                        orientation_format: str = "quaternion_xyzw") -> ImuArrayGeometry:
        """From `imu_names` (k) and `imu_orientations`: per IMU a quaternion x, y, z, w
        (4k values), w, x, y, z (`orientation_format` quaternion_wxyz) or URDF's roll,
        pitch, yaw in radians (rpy, 3k values)."""
        if orientation_format not in ORIENTATION_FORMATS:
            raise ConfigError(f"orientation_format is '{orientation_format}', expected one "
                              f"of: {', '.join(ORIENTATION_FORMATS)}")
        per = ORIENTATION_FORMATS[orientation_format]
        names = [str(s) for s in imu_names]
        k = len(names)
        if k < 2:
            raise ConfigError(
                f"imu_names: {k} IMU(s) given, at least 2 are needed (two IMUs detect a fault, "
                "three isolate the faulty one)")
        for name in names:
            if not name.strip() or "/" in name:
                raise ConfigError(f"imu_names: '{name}' is not a name (empty, or holds a '/'; "
                                  "the channel ids are NAME/x, NAME/y, NAME/z)")
        dupes = sorted({s for s in names if names.count(s) > 1})
        if dupes:
            raise ConfigError(f"imu_names: duplicate names: {', '.join(dupes)}")
        try:
            flat = np.asarray(imu_orientations, dtype=float).ravel()
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"imu_orientations must be numbers: {exc}") from None
        what = {"quaternion_xyzw": "the quaternion x, y, z, w",
                "quaternion_wxyz": "the quaternion w, x, y, z",
                "rpy": "roll, pitch, yaw in radians"}[orientation_format]
        if flat.size != per * k:
            raise ConfigError(
                f"imu_orientations has {flat.size} values for {k} IMUs: {per} per IMU are "
                f"needed ({what} of each IMU frame in the body frame; orientation_format "
                f"{orientation_format})")
        if not np.isfinite(flat).all():
            raise ConfigError(f"imu_orientations holds a value that is not finite ({what})")
        rows, quats = [], []
        given = flat.reshape(k, per)
        for name, q, v in zip(names, _quaternions(flat, k, orientation_format), given,
                              strict=True):
            norm = float(np.linalg.norm(q))
            if abs(norm - 1.0) > QUATERNION_TOLERANCE:
                identity = "1, 0, 0, 0" if orientation_format == "quaternion_wxyz" \
                    else "0, 0, 0, 1"
                raise ConfigError(
                    f"imu_orientations of '{name}': ({', '.join(f'{x:g}' for x in v)}) is not a "
                    f"unit quaternion (norm {norm:g}; {what}, the identity is {identity})")
            quats.append(q / norm)
            rows.append(rotation(q / norm).T)  # the columns of R: the IMU's axes in the body
        H = np.vstack(rows)
        H.setflags(write=False)
        ids = tuple(f"{name}/{a}" for name in names for a in AXES)
        groups = tuple(name for name in names for _ in AXES)
        Q = np.array(quats)
        Q.setflags(write=False)
        return cls(tuple(names), ids, H, groups, Q)

    def parameters(self) -> dict[str, list]:
        """The contract's shared parameters for this array (for the FDI's parameter file)."""
        return {"sensor_ids": list(self.sensor_ids),
                "sensor_axes": [float(round(v, 12)) + 0.0 for v in self.H.ravel()],
                "sensor_groups": list(self.sensor_groups)}


@dataclass
class _Samples:
    """One IMU's accepted samples (oldest first) and what was dropped."""

    stamps: deque[int] = field(default_factory=deque)
    values: deque[np.ndarray] = field(default_factory=deque)
    jump: tuple[int, np.ndarray] | None = None  # a jump ahead held out
    dropped_backwards: int = 0
    dropped_jumps: int = 0
    received: int = 0
    epochs_missing: int = 0
    missing_run: int = 0  # the latest epochs in a row it was missing from

    @property
    def newest(self) -> int | None:
        return self.stamps[-1] if self.stamps else None


class EpochSynchronizer:
    """Interpolates k IMUs' samples to common epochs (the module's pairing rule).

    `add(i, stamp_ns, rates)` takes IMU i's sample (its three rates in its own frame, rad/s)
    and returns the epochs it completes: (stamp_ns, readings) with readings of length 3k in
    the order of `ImuArrayGeometry.sensor_ids`, NaN where an IMU could not be interpolated.
    """

    def __init__(self, k: int, rate_hz: float, *, max_sample_gap: float,
                 max_latency: float, start_wait: float = 1.0) -> None:
        if not rate_hz > 0.0 or not math.isfinite(rate_hz):
            raise ConfigError(f"rate_hz must be a positive number of epochs per second "
                              f"({rate_hz})")
        self.k = k
        self.period_ns = max(1, round(1e9 / rate_hz))
        self.max_gap_ns = round(max_sample_gap * 1e9)
        self.latency_ns = round(max_latency * 1e9)
        self.start_wait_ns = round(start_wait * 1e9)
        self.imus = [_Samples() for _ in range(k)]
        self._next: int | None = None  # the index j of the next epoch t_j = j · period
        self.epochs = 0
        self.skipped = 0  # grid epochs no IMU could give
        self._frontier: int | None = None  # the consensus stamp, at the last sample
        self._stalled = 0  # samples taken since the consensus moved

    def add(self, i: int, stamp_ns: int, rates: Sequence[float]) -> list[tuple[int, np.ndarray]]:
        """IMU i's sample; the epochs it completes, oldest first. TypeError for a stamp
        that is not an integer (nanoseconds)."""
        stamp_ns = operator.index(stamp_ns)
        imu = self.imus[i]
        imu.received += 1
        value = np.asarray(rates, dtype=float).reshape(3)  # NaN stays NaN: a missing reading
        last = imu.newest
        if stamp_ns <= 0:
            imu.dropped_backwards += 1
            return []
        if last is None or 0 < stamp_ns - last <= self.max_gap_ns:
            if imu.jump is not None:  # the held one was an outlier
                imu.dropped_jumps += 1
                imu.jump = None
            self._append(imu, stamp_ns, value)
        else:
            # too far ahead to interpolate across, or not after the last one: a new time
            # base only if the IMU's next sample follows it (one stray stamp changes nothing)
            held = imu.jump
            if held is None or not 0 < stamp_ns - held[0] <= self.max_gap_ns:
                if held is not None:
                    imu.dropped_jumps += 1
                if stamp_ns <= last:
                    imu.dropped_backwards += 1  # until the next sample says otherwise
                imu.jump = (stamp_ns, value)
                return []
            imu.jump = None
            if held[0] <= last:  # the IMU's clock stepped back: start its samples afresh
                imu.dropped_backwards -= 1
                imu.stamps.clear()
                imu.values.clear()
            self._append(imu, *held)
            self._append(imu, stamp_ns, value)
        if len(imu.stamps) > MAX_SAMPLES:  # an IMU far ahead of the others
            imu.stamps.popleft()
            imu.values.popleft()
        if self._next is None and not self._start():
            return []
        return self._emit()

    def _start(self) -> bool:
        """Whether the epochs have begun: at the first epoch every IMU can give once each has
        sent a sample (drivers start at different times), or, `start_wait` after the first
        sample with some IMU still silent, at the first epoch any can give."""
        firsts = [imu.stamps[0] for imu in self.imus if imu.stamps]
        if len(firsts) == self.k:
            begin = max(firsts)
        elif max(imu.newest for imu in self.imus if imu.stamps) - min(firsts) >= \
                self.start_wait_ns:
            begin = min(firsts)
        else:
            return False
        self._next = -(-begin // self.period_ns)  # the first epoch at or after it
        return True

    @staticmethod
    def _append(imu: _Samples, stamp_ns: int, value: np.ndarray) -> None:
        imu.stamps.append(stamp_ns)
        imu.values.append(value)

    def _ahead(self, newest: list[int | None]) -> int:
        """How far the stamps have come: with three IMUs or more, the second furthest (one
        IMU whose clock runs ahead must not make the others late), unless that has not
        moved for STALL_SAMPLES samples (the others dead); with two, the furthest."""
        known = sorted((s for s in newest if s is not None), reverse=True)
        if self.k < 3 or len(known) < 2:
            return known[0]
        consensus = known[1]
        if consensus != self._frontier:
            self._frontier, self._stalled = consensus, 0
        else:
            self._stalled += 1
        return known[0] if self._stalled > STALL_SAMPLES else consensus

    def _emit(self) -> list[tuple[int, np.ndarray]]:
        out: list[tuple[int, np.ndarray]] = []
        assert self._next is not None
        newest = [imu.newest for imu in self.imus]
        ahead = self._ahead(newest)
        while True:
            t = self._next * self.period_ns
            if ahead < t:  # the IMUs have not reached t: nothing can be given there yet
                break
            # an IMU that has no sample at or after t is waited for, unless it is dead: it
            # cannot bracket t and was missing from the last DEAD_EPOCHS epochs (or never
            # sent anything)
            ready = all(s is None or s >= t or (
                s < t - self.max_gap_ns and imu.missing_run >= DEAD_EPOCHS)
                for s, imu in zip(newest, self.imus, strict=True))
            if not ready and ahead < t + self.latency_ns:
                break
            readings = np.concatenate([self._at(imu, t) for imu in self.imus])
            if np.isnan(readings).all():
                self.skipped += 1
                self._next = self._skip_to(t)
            else:
                out.append((t, readings))
                self.epochs += 1
                self._next += 1
            for imu, part in zip(self.imus, readings.reshape(self.k, 3), strict=True):
                if np.isnan(part).all():
                    imu.epochs_missing += 1
                    imu.missing_run += 1
                else:
                    imu.missing_run = 0
            self._trim(t)
        return out

    def _skip_to(self, t: int) -> int:
        """The next epoch index after t where some IMU may bracket (its next sample)."""
        after = [s for imu in self.imus for s in imu.stamps if s > t]
        if not after:
            return self._next + 1  # type: ignore[operator]
        return max(self._next + 1, -(-min(after) // self.period_ns))  # type: ignore[operator]

    def _at(self, imu: _Samples, t: int) -> np.ndarray:
        """IMU's rates interpolated at t (NaN: no two samples bracket t close enough)."""
        stamps = imu.stamps
        # the last sample at or before t: after `_trim`, the first one (from the oldest,
        # since an IMU whose clock runs ahead may hold thousands, all after t)
        if not stamps or stamps[0] > t:
            return _NAN3
        j, n = 0, len(stamps)
        while j + 1 < n and stamps[j + 1] <= t:
            j += 1
        a = stamps[j]
        if a == t:
            return imu.values[j]
        if j + 1 >= len(stamps):
            return _NAN3
        b = stamps[j + 1]
        if b - a > self.max_gap_ns:
            return _NAN3
        va, vb = imu.values[j], imu.values[j + 1]
        return va + (vb - va) * ((t - a) / (b - a))

    def _trim(self, t: int) -> None:
        """Forget samples no later epoch needs: all but the last one at or before t."""
        for imu in self.imus:
            stamps = imu.stamps
            while len(stamps) > 1 and stamps[1] <= t:
                stamps.popleft()
                imu.values.popleft()


_NAN3 = np.full(3, np.nan)
_NAN3.setflags(write=False)
