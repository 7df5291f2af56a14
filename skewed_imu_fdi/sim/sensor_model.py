"""Sensor and fault model: eq. (16) with misalignment, scale-factor and bias errors and white
noise, the faults of eq. (2) and a few more, and the motions the array sees. Seeded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.geometry import Geometry
from ..core.parity import perpendicular_frames

EARTH_RATE = 7.2921150e-5  # rad/s
FAULT_KINDS = ("bias", "ramp", "stuck", "noise", "intermittent", "scale", "dead")


@dataclass(frozen=True)
class SensorErrors:
    """Per-sensor scale factor s_i, misalignments μ_i (two components ⟂ h_i), bias b_i."""

    scale_factor: np.ndarray
    misalignment: np.ndarray  # n×2
    bias: np.ndarray

    @classmethod
    def draw(
        cls,
        n: int,
        rng: np.random.Generator,
        misalignment_stddev: float,
        scale_factor_stddev: float,
        bias_stddev: float,
    ) -> SensorErrors:
        return cls(
            scale_factor=rng.normal(0.0, scale_factor_stddev, n),
            misalignment=rng.normal(0.0, misalignment_stddev, (n, 2)),
            bias=rng.normal(0.0, bias_stddev, n),
        )

    @classmethod
    def none(cls, n: int) -> SensorErrors:
        return cls(np.zeros(n), np.zeros((n, 2)), np.zeros(n))


def effective_axes(H: np.ndarray, errors: SensorErrors) -> np.ndarray:
    """(I + H_se)(H + H_me): rows (1 + s_i)(h_i + μ_i1 u_i1 + μ_i2 u_i2), eq. (16)."""
    U = perpendicular_frames(H)
    Hme = np.einsum("ij,ijk->ik", errors.misalignment, U)
    return (1.0 + errors.scale_factor)[:, None] * (H + Hme)


@dataclass(frozen=True)
class Fault:
    """A fault on one sensor from `start` (s after the first sample) to `end` (None: never).

    kind: bias (step of `magnitude` rad/s), ramp (drift of `magnitude` rad/s per s), stuck
    (output frozen at its last healthy value), noise (extra white noise of std `magnitude`),
    intermittent (spikes of `magnitude` rad/s with probability `duty` per sample),
    scale (extra scale-factor error `magnitude`, dimensionless), dead (reads 0: a gyro, or an
    IMU, that lost power but still sends messages).
    """

    sensor: str
    kind: str
    start: float
    magnitude: float
    end: float | None = None
    duty: float = 0.1

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind '{self.kind}' unknown, expected one of {FAULT_KINDS}")


@dataclass
class Motion:
    """Body rate over time: static Earth rate, sinusoids on top of it, or a recording.

    `start` (s) keeps the array still (Earth rate only) before the motion begins, as a robot
    that sits still at power-up; the motion then runs from its own time 0. `axis_starts`
    (s of the motion's time) starts each axis's sinusoid on its own, from phase `phase`: a
    robot that turns about one axis first and about the others later."""

    kind: str = "static"
    latitude_deg: float = 45.0
    amplitude: Sequence[float] = (0.0, 0.0, 0.0)
    frequency: Sequence[float] = (0.0, 0.0, 0.0)
    phase: Sequence[float] = (0.0, 0.0, 0.0)
    recording: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    start: float = 0.0
    axis_starts: Sequence[float] = (0.0, 0.0, 0.0)

    def rate(self, t: np.ndarray) -> np.ndarray:
        lat = np.radians(self.latitude_deg)
        earth = EARTH_RATE * np.array([np.cos(lat), 0.0, -np.sin(lat)])  # NED, body = level
        w = np.tile(earth, (t.size, 1))
        moving = t >= self.start if self.start > 0 else None
        if moving is not None:
            t = np.maximum(t - self.start, 0.0)
        if self.kind == "sinusoid":
            a = np.asarray(self.amplitude, float)
            f = np.asarray(self.frequency, float)
            ph = np.asarray(self.phase, float)
            s0 = np.asarray(self.axis_starts, float)
            if np.any(s0 != 0.0):
                ta = t[:, None] - s0
                w = w + np.where(ta >= 0.0, a * np.sin(2 * np.pi * f * ta + ph), 0.0)
            else:
                w = w + a * np.sin(2 * np.pi * f * t[:, None] + ph)
        elif self.kind == "recording":
            if self.recording is None:
                raise ValueError("motion 'recording' needs recorded times and rates")
            rt, rw = self.recording
            rt = rt - rt[0]
            span = rt[-1]
            tt = np.mod(t, span) if span > 0 else np.zeros_like(t)  # loop a short recording
            w = w + np.column_stack([np.interp(tt, rt, rw[:, j]) for j in range(3)])
        elif self.kind != "static":
            raise ValueError(f"motion '{self.kind}' unknown: static, sinusoid or recording")
        if moving is not None:
            w[~moving] = earth
        return w


@dataclass(frozen=True)
class Simulation:
    """Sampled output of a scenario."""

    t: np.ndarray  # s since the first sample
    readings: np.ndarray  # N×n rad/s
    truth: np.ndarray  # N×3 true body rate
    faulty: np.ndarray  # N×n bool: sensor i faulty at sample j
    errors: SensorErrors


def simulate(
    geometry: Geometry,
    *,
    rate_hz: float,
    duration: float,
    noise_stddev: float,
    errors: SensorErrors,
    motion: Motion,
    faults: Sequence[Fault] = (),
    rng: np.random.Generator,
    bias_random_walk: float = 0.0,
) -> Simulation:
    """m = (I + H_se)(H + H_me) ω + b(t) + B b_f + η, eq. (16) with the faults of eq. (2);
    b(t) starts at the drawn biases and walks with density `bias_random_walk` (rad/s/√s)."""
    N = int(round(duration * rate_hz))
    t = np.arange(N) / rate_hz
    w = motion.rate(t)
    Heff = effective_axes(geometry.H, errors)
    m = w @ Heff.T + errors.bias + rng.normal(0.0, noise_stddev, (N, geometry.n))
    if bias_random_walk > 0 and N > 1:
        # drawn after the noise, so that a run without drift keeps its readings bit for bit
        steps = rng.normal(0.0, bias_random_walk * np.sqrt(1.0 / rate_hz), (N - 1, geometry.n))
        m[1:] += np.cumsum(steps, axis=0)
    faulty = np.zeros((N, geometry.n), dtype=bool)
    for f in faults:
        i = geometry.index(f.sensor)
        on = (t >= f.start) & ((t < f.end) if f.end is not None else True)
        faulty[:, i] |= on
        if not on.any():
            continue
        if f.kind == "bias":
            m[on, i] += f.magnitude
        elif f.kind == "ramp":
            m[on, i] += f.magnitude * (t[on] - f.start)
        elif f.kind == "stuck":
            first = int(np.argmax(on))
            m[on, i] = m[first - 1, i] if first > 0 else m[0, i]
        elif f.kind == "noise":
            m[on, i] += rng.normal(0.0, f.magnitude, int(on.sum()))
        elif f.kind == "intermittent":
            spikes = rng.random(int(on.sum())) < f.duty
            m[np.flatnonzero(on)[spikes], i] += f.magnitude
        elif f.kind == "scale":
            m[on, i] += f.magnitude * (w[on] @ Heff[i])
        elif f.kind == "dead":
            m[on, i] = 0.0
    return Simulation(t, m, w, faulty, errors)
