"""The mounting check of an array of 3-axis IMUs: over the first CHECK_SECONDS of epochs,
each IMU's rates turned into the body frame by its stated orientation must agree with the
others' within their noise. One that disagrees by far more (FAR times what the noise gives)
while the others agree among themselves is mounted otherwise than `imu_orientations` says:
a configuration error, said as one (the IMU, the size of the disagreement, the likely
cause), not a fault for the FDI to isolate.

The epochs of the check are held back and released together once it has passed; after a
configuration error none goes out (as after a bad parameter: the FDI is never shown the
wrong mounting, so it neither isolates the IMU nor builds a rate from it). Causes tried, in
order: the quaternion written w, x, y, z (Eigen's order), the inverse rotation (body in IMU
instead of IMU in body), one axis reversed; else the orientation its rates fit best
(Wahba's problem, by the SVD) and its angle from the stated one. A still array shows no
mounting (the disagreement is the rotation error times the rate): the check then passes,
saying so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .imu_array import rotation

#: the span of stamps the check looks at, s
CHECK_SECONDS = 0.5
#: an IMU whose disagreement is this many times what its noise gives is misconfigured
FAR = 10.0
#: the others "agree" within this many times what their noise gives, and so does a cause
CLOSE = 3.0


@dataclass(frozen=True, slots=True)
class MountingVerdict:
    """What the check found: `imu` the index of the misconfigured IMU (None: none, or not
    one that can be named), `error` whether it is a configuration error, the RMS
    disagreement (rad/s per axis) beside what the noise gives, and the message."""

    imu: int | None
    error: bool
    disagreement: float
    noise: float
    message: str


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else 0.0


def best_rotation(y: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The rotation R minimising Σ |R y_t − c_t|² (Wahba's problem; Kabsch's SVD)."""
    U, _, Vt = np.linalg.svd(c.T @ y)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def _quaternion(R: np.ndarray) -> np.ndarray:
    """The unit quaternion x, y, z, w of a rotation matrix (w ≥ 0)."""
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2,
                      R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2,
                      R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2,
                      R[1, 0] - R[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def _angle(R1: np.ndarray, R2: np.ndarray) -> float:
    """The angle of the rotation between two orientations, degrees."""
    c = (float(np.trace(R1.T @ R2)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def likely_cause(q: np.ndarray, y: np.ndarray, c: np.ndarray, tolerance: float) -> str:
    """Why IMU readings y (IMU frame, N × 3) stated at orientation q (x, y, z, w) disagree
    with the others' body rate c (N × 3): the first mistake whose correction brings them
    within `tolerance` (RMS per axis), else the orientation they fit best."""
    x1, y1, z1, w1 = q
    tries = [
        ("the quaternion looks written in w, x, y, z order (Eigen's); imu_orientations "
         "takes x, y, z, w (or set orientation_format quaternion_wxyz)",
         rotation(np.array([y1, z1, w1, x1]))),
        ("the quaternion looks inverted (the body in the IMU frame): imu_orientations takes "
         "the IMU frame's orientation in the body frame",
         rotation(np.array([-x1, -y1, -z1, w1]))),
    ]
    for R, text in ((R, text) for text, R in tries):
        if _rms(y @ R.T - c) <= tolerance:
            return text
    R0 = rotation(q)
    for a, name in enumerate("xyz"):
        flip = np.ones(3)
        flip[a] = -1.0
        if _rms((y * flip) @ R0.T - c) <= tolerance:
            return (f"its {name} axis looks reversed (a sign in the driver, or the mounting "
                    "is a mirror image)")
    R = best_rotation(y, c)
    if _rms(y @ R.T - c) <= tolerance:
        qb = _quaternion(R)
        return ("its rates fit the others at the orientation x, y, z, w = "
                f"{', '.join(f'{v:.4g}' for v in qb)}, {_angle(R0, R):.3g}° from the stated one")
    return "no rotation of its axes makes it agree (a wrong scale, or the wrong topic)"


class MountingCheck:
    """The check over the first CHECK_SECONDS of epochs (readings NAME/x, y, z per IMU, in
    its own frame); `add` returns None while it collects, then its verdict once."""

    def __init__(self, names: Sequence[str], quaternions: np.ndarray, noise_stddev: float,
                 seconds: float = CHECK_SECONDS) -> None:
        self.names = tuple(names)
        self.k = len(self.names)
        self.quaternions = np.asarray(quaternions, dtype=float)
        self.R = np.array([rotation(q) for q in self.quaternions])
        self.sigma = float(noise_stddev)
        self.span_ns = int(seconds * 1e9)
        self._first: int | None = None
        self._rows: list[np.ndarray] = []
        self.verdict: MountingVerdict | None = None

    def add(self, stamp_ns: int, readings: np.ndarray) -> MountingVerdict | None:
        """One epoch; the verdict at the first epoch `seconds` after the first."""
        if self.verdict is not None:
            return None
        if self._first is None:
            self._first = stamp_ns
        y = np.asarray(readings, dtype=float).reshape(self.k, 3)
        if np.isfinite(y).all():
            self._rows.append(y)
        if stamp_ns - self._first < self.span_ns:
            return None
        self.verdict = self.decide()
        return self.verdict

    def decide(self) -> MountingVerdict:
        """The verdict on the epochs so far."""
        if len(self._rows) < 3:
            return MountingVerdict(None, False, 0.0, 0.0, "too few whole epochs to check "
                                   "the mountings")
        Y = np.array(self._rows)  # N × k × 3, IMU frames
        B = np.einsum("kij,nkj->nki", self.R, Y)  # body frame
        if self.k < 3:
            return self._two(B)
        m = self.k - 1
        ratios, spreads, sigmas = [], [], []
        for i in range(self.k):
            rest = np.delete(B, i, axis=1)
            c = rest.mean(axis=1)
            spread = _rms(rest - c[:, None, :]) / math.sqrt(1.0 - 1.0 / m)
            sigma = self.sigma if self.sigma > 0 else spread  # the rest's noise
            sigmas.append(max(sigma, 1e-300))
            ratios.append(_rms(B[:, i] - c) / (sigmas[-1] * math.sqrt(1.0 + 1.0 / m)))
            spreads.append(spread / sigmas[-1])
        i = int(np.argmax(ratios))
        noise = sigmas[i] * math.sqrt(1.0 + 1.0 / m)
        d = ratios[i] * noise
        if ratios[i] <= FAR:
            return MountingVerdict(None, False, d, noise, self._agree(B, noise))
        if spreads[i] > CLOSE:
            return MountingVerdict(
                None, True, d, noise,
                f"the IMUs disagree among themselves by {d:.3g} rad/s RMS ({ratios[i]:.0f} "
                "times what noise gives) from the first epochs, and no one IMU explains it: "
                "check imu_orientations and orientation_format")
        c = np.delete(B, i, axis=1).mean(axis=1)
        cause = likely_cause(self.quaternions[i], Y[:, i], c, CLOSE * noise)
        return MountingVerdict(
            i, True, d, noise,
            f"{self.names[i]} is mounted otherwise than imu_orientations states: from the "
            f"first epochs its rates disagree with the other IMUs' by {d:.3g} rad/s RMS, "
            f"{ratios[i]:.0f} times what noise gives; {cause}. No epoch goes out until the "
            "configuration is fixed")

    def _two(self, B: np.ndarray) -> MountingVerdict:
        """Two IMUs: a disagreement is seen, but not which one is wrong."""
        diff = B[:, 0] - B[:, 1]
        if self.sigma <= 0:
            return MountingVerdict(None, False, _rms(diff), 0.0, "two IMUs and no "
                                   "noise_stddev: their mountings are not checked")
        noise = self.sigma * math.sqrt(2.0)
        d = _rms(diff)
        if d <= FAR * noise:
            return MountingVerdict(None, False, d, noise, self._agree(B, noise))
        return MountingVerdict(None, True, d, noise,
                               f"{self.names[0]} and {self.names[1]} disagree by {d:.3g} "
                               f"rad/s RMS ({d / noise:.0f} times what noise gives) from the "
                               "first epochs: one of their imu_orientations is wrong")

    def _agree(self, B: np.ndarray, noise: float) -> str:
        """The passing verdict's words: agreed, or not seen (a still array)."""
        rate = _rms(B.mean(axis=1))  # per axis
        if rate <= FAR * noise:
            return ("the array was nearly still during the mounting check (rate "
                    f"{rate * math.sqrt(3.0):.3g} rad/s): a wrong mounting would not show yet")
        return f"the IMUs' mountings agree (rate {rate * math.sqrt(3.0):.3g} rad/s)"


class MountingGate:
    """The epochs through the mounting check: held while it collects, released together
    once it has passed, and every later epoch at once; none after a configuration error."""

    def __init__(self, check: MountingCheck) -> None:
        self.check = check
        self._held: list[tuple[int, np.ndarray]] = []
        self.told = False  # (for the caller: whether the verdict was reported)

    @property
    def verdict(self) -> MountingVerdict | None:
        return self.check.verdict

    def push(self, stamp_ns: int, readings: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """The epochs that go out after this one came in."""
        v = self.check.verdict
        if v is not None:
            return [] if v.error else [(stamp_ns, readings)]
        self._held.append((stamp_ns, readings))
        if self.check.add(stamp_ns, readings) is None:
            return []
        return self.flush()

    def flush(self) -> list[tuple[int, np.ndarray]]:
        """The held epochs, decided on what there is (the input ended within the check)."""
        if self.check.verdict is None:
            self.check.verdict = self.check.decide()
        out, self._held = self._held, []
        return [] if self.check.verdict.error else out
