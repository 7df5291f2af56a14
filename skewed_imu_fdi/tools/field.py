"""Field conditions: what the compensation filter meets on real robots (issue 10).

The paper's conditions (a maneuver from the first epoch, constant sensor errors) are the
lab's. A robot sits still at power-up and then drives off; it turns about one axis for a
long time before the others; its motion is a person's hand or a drone's flight; its gyro
biases wander for hours. Each of these cases is a healthy run that must raise nothing, and
the same run with a fault that must be isolated, and only it:

* motions (`MOTIONS`): ``still3`` and ``still10`` (still for 3 s or 10 s, then turning at a
  few tenths of rad/s), ``one_axis`` (about x alone for a minute, then about all three),
  ``sparkfun`` and ``ardrone`` (the angular velocity of the two real IMU recordings in
  bags/real/, hand-held up to 40 rad/s, and flown with a flip to 7 rad/s and still stretches
  between), ``drift30`` (30 minutes of maneuvering with a bias random walk of 2e-6
  rad/s/√s on every gyro, `bias_random_walk` set to match);
* sensor errors (`ERROR_LEVELS`): the paper's misalignment (0.018° = 3.14e-4 rad) and ten
  times it, scale factor 0.001, initial biases of 5 σ, noise σ = 1e-4 rad/s at 200 Hz;
* faults (`FAULTS`): a bias step of 20 σ (isolated within 1 s) and a ramp of 5 σ per second
  (within 6 s), on one gyro, 2 s after the last change of motion (``drift30``: after 20
  minutes of drift; ``ardrone``: during the flip). With every parity direction tested each
  is far above its isolation limit; a configuration that tests fewer (parity_dimensions)
  must isolate it only where it reaches 1.5 times the isolation limit of the directions it
  keeps by its bound, and must never isolate another gyro.

Every geometry of the campaign (dodecahedron, cone, random7) runs every motion; the faulty
gyro rotates with the motion so that the cases cover the sensors. Each healthy run is done
once; its faulty cases continue from a copy of the engine at the fault start (the readings
up to it are the healthy run's, bit for bit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from ..core.engine import FdiConfig, FdiEngine
from ..core.results import ISOLATED
from ..sim.sensor_model import Fault, Motion, SensorErrors, simulate
from .limits import design_limits
from .montecarlo import (
    GEOMETRIES,
    T0_NS,
    EngineSnapshot,
    build_geometry,
    engine_parameters,
    engine_settings,
    seed_sequence,
    stamps_of,
)

RATE_HZ = 200.0
NOISE = 1e-4  # rad/s per sample
BIAS_SIGMAS = 5.0  # initial biases, 1-sigma, in units of the noise
DRIFT = 2e-6  # rad/s/sqrt(s), the drift30 motion's bias random walk
ERROR_LEVELS = {"paper": 3.1416e-4, "x10": 3.1416e-3}  # misalignment 1-sigma, rad
SCALE_FACTOR = 1e-3


@dataclass(frozen=True)
class FieldMotion:
    """A motion of the field campaign: how long, when it first moves, when the fault comes."""

    name: str
    description: str
    duration: float  # s
    moving_from: float  # s: the end of the still start (0: moving from the first epoch)
    fault_start: float  # s
    change: float  # s: the last change of motion (a still start's end, new axes turning)
    drift: float = 0.0  # bias random walk of the gyros, rad/s/sqrt(s)
    sinusoid: tuple[tuple[float, ...], ...] = ()  # amplitude, frequency, phase, axis starts
    recording: str = ""  # a file in bags/real/ros1_imu

    def motion(self) -> Motion:
        if self.recording:
            return Motion("recording", recording=_recording(self.recording))
        amp, freq, phase, starts = self.sinusoid
        return Motion("sinusoid", amplitude=amp, frequency=freq, phase=phase,
                      axis_starts=starts, start=self.moving_from)


def real_bags_dir() -> Path:
    """bags/real/ros1_imu beside config/: the clone's, else the installed share/ folder's."""
    from .demo import config_dir

    return config_dir().parent / "bags" / "real" / "ros1_imu"


@cache
def _recording(name: str) -> tuple[np.ndarray, np.ndarray]:
    from ..io.bags import read_imu_angular_velocity

    return read_imu_angular_velocity(real_bags_dir() / name)


MOTIONS: dict[str, FieldMotion] = {m.name: m for m in (
    FieldMotion("still3", "still 3 s, then (0.3, 0.2, 0.1) rad/s at (0.3, 0.5, 0.7) Hz",
                15.0, 3.0, 5.0, 3.0,
                sinusoid=((0.3, 0.2, 0.1), (0.3, 0.5, 0.7), (0.0, 1.0, 2.0), (0.0, 0.0, 0.0))),
    FieldMotion("still10", "still 10 s, then (0.5, 0.3, 0.2) rad/s at (0.2, 0.3, 0.4) Hz",
                25.0, 10.0, 12.0, 10.0,
                sinusoid=((0.5, 0.3, 0.2), (0.2, 0.3, 0.4), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))),
    FieldMotion("one_axis", "0.5 rad/s about x alone for 60 s, then about all three axes",
                75.0, 0.0, 62.0, 60.0,
                sinusoid=((0.5, 0.3, 0.2), (0.3, 0.5, 0.7), (0.0, 0.0, 0.0), (0.0, 60.0, 60.0))),
    FieldMotion("sparkfun", "the hand-held SparkFun Razor recording (to 40 rad/s)",
                30.0, 2.0, 4.0, 2.0, recording="sparkfun_razor.bag"),
    FieldMotion("ardrone", "the AR.Drone recording: still 6 s, flown, a flip to 7 rad/s",
                90.0, 6.0, 37.0, 6.0, recording="ardrone_imu.bag"),
    FieldMotion("drift30", "30 min at (0.5, 0.3, 0.2) rad/s, bias random walk 2e-6 /√s",
                1800.0, 0.0, 1200.0, 0.0, drift=DRIFT,
                sinusoid=((0.5, 0.3, 0.2), (0.3, 0.5, 0.7), (0.0, 1.0, 2.0), (0.0, 0.0, 0.0))),
)}


#: the constant-error twin of drift30, for the cost of drift (compensation_report only)
REFERENCES: dict[str, FieldMotion] = {
    "const30": FieldMotion("const30", "drift30's motion with constant biases", 1800.0, 0.0,
                           1200.0, 0.0, sinusoid=MOTIONS["drift30"].sinusoid),
}


def field_motion(name: str) -> FieldMotion:
    return MOTIONS[name] if name in MOTIONS else REFERENCES[name]


@dataclass(frozen=True)
class FieldFault:
    name: str
    kind: str
    sigmas: float  # size in units of the noise (ramp: per second)
    bound: float  # s from the fault start by which the faulty gyro must be isolated
    after: float  # s of run after the fault start


#: a field fault must be isolated when it is this many times the isolation limit by its bound
MUST_ISOLATE = 1.5
FAULTS: dict[str, FieldFault] = {f.name: f for f in (
    FieldFault("step", "bias", 20.0, 1.0, 3.0),
    FieldFault("ramp", "ramp", 5.0, 6.0, 8.0),
)}


def field_config(geometry: Any, errors: str, motion: FieldMotion,
                 detector: str = "mvt") -> FdiConfig:
    """The FDI of a field case: the contract's shared parameters only (engine defaults but
    the detector)."""
    return FdiConfig.from_parameters({
        **engine_parameters(geometry, NOISE), **engine_settings(detector),
        "misalignment_stddev": ERROR_LEVELS[errors],
        "scale_factor_stddev": SCALE_FACTOR, "bias_stddev": BIAS_SIGMAS * NOISE,
        "bias_random_walk": motion.drift})


def faulty_sensor(gname: str, mname: str, n: int) -> int:
    """The gyro the faults of (geometry, motion) go on: rotates over motions and geometries."""

    names = [*MOTIONS, *REFERENCES]
    return (names.index(mname) + 2 * list(GEOMETRIES).index(gname)) % n


def _simulate(geometry: Any, errors: SensorErrors, motion: FieldMotion,
              seed: np.random.SeedSequence, faults: tuple[Fault, ...] = ()) -> Any:
    return simulate(geometry, rate_hz=RATE_HZ, duration=motion.duration,
                    noise_stddev=NOISE, errors=errors, motion=motion.motion(), faults=faults,
                    rng=np.random.default_rng(seed), bias_random_walk=motion.drift)


def widening_summary(t: np.ndarray, widening: np.ndarray, motion: FieldMotion,
                     calibrated: float | None) -> dict[str, float | None]:
    """The window test's MDF factor once calibrated: before the last change of motion (a
    still start), in the 5 s after it (max, median), how long after it the factor stays above
    1.5, and the median over the last minute (or the last fifth of a short run)."""
    def stat(mask: np.ndarray, fn: Any) -> float | None:
        return float(fn(widening[mask])) if mask.any() else None

    settled = t >= (calibrated if calibrated is not None else np.inf)
    tail = t >= t[-1] - min(60.0, 0.2 * t[-1])
    after = (t >= motion.change) & settled
    start = after & (t < motion.change + 5.0)
    before = (t < motion.change) & settled
    high = np.flatnonzero(after & (widening > 1.5))
    return {"before_change_max": stat(before, np.max), "after_change_max": stat(start, np.max),
            "after_change_median": stat(start, np.median),
            "above_1_5_for": float(t[high[-1]] - motion.change) if high.size else 0.0,
            "end_median": stat(tail & settled, np.median)}


def run_field_task(gname: str, errors: str, mname: str, faults: tuple[str, ...] = tuple(FAULTS),
                   seed: int = 0, detector: str = "mvt") -> list[dict[str, Any]]:
    """One geometry, error level and motion: the healthy run and its faulty cases."""

    geometry = build_geometry(gname)
    motion = field_motion(mname)
    err_seed, noise_seed = seed_sequence("field", gname, errors, mname, seed).spawn(2)
    sensor_errors = SensorErrors.draw(geometry.n, np.random.default_rng(err_seed),
                                      ERROR_LEVELS[errors], SCALE_FACTOR, BIAS_SIGMAS * NOISE)
    sim = _simulate(geometry, sensor_errors, motion, noise_seed)
    stamps = stamps_of(sim.t)
    config = field_config(geometry, errors, motion, detector)
    engine = FdiEngine(config)
    j0 = int(np.searchsorted(sim.t, motion.fault_start - 1e-12))
    widening = np.ones(sim.t.size)
    snapshot: EngineSnapshot | None = None
    prefix: list[Any] = []  # the events before the fault
    for j in range(sim.t.size):
        if j == j0:
            snapshot, prefix = EngineSnapshot(engine), list(engine.events)
        widening[j] = engine.step_array(int(stamps[j]), sim.readings[j]).widening
    cal = None if engine.calibrated_at is None else \
        (engine.calibrated_at[0] - T0_NS) / 1e9
    j = faulty_sensor(gname, mname, geometry.n)
    # the limits of the directions the configuration tests (parity_dimensions: fewer)
    mdf, iso_limit = (float(x[j]) for x in design_limits(config, geometry.H, NOISE))
    base = {"geometry": gname, "errors": errors, "motion": mname, "duration": motion.duration,
            "calibrated": cal}
    healthy_events = [e.to_json() for e in engine.events]
    out = [{**base, "case": "healthy", "sensor": None, "events": healthy_events,
            "alarms": sum(e["kind"] == "detected" for e in healthy_events),
            "excluded": engine.excluded_ids, "measured_noise": engine.noise.measured,
            "widening": widening_summary(sim.t, widening, motion, cal), "mdf": mdf,
            "passed": not healthy_events and not engine.excluded_ids}]
    assert snapshot is not None
    for fname in faults:
        fault = FAULTS[fname]
        sid = geometry.sensor_ids[j]
        start = float(sim.t[j0])
        end = min(motion.duration, start + fault.after)
        f = Fault(sid, fault.kind, start, fault.sigmas * NOISE)
        # the whole run, with the same seed: up to the fault it is the healthy one's, bit for
        # bit (the drift's random walk is drawn over the whole run)
        fsim = _simulate(geometry, sensor_errors, motion, noise_seed, (f,))
        assert np.array_equal(fsim.readings[:j0], sim.readings[:j0])
        eng = snapshot.engine()
        iso_at = None
        wrong: list[str] = []
        for k in range(j0, int(np.searchsorted(fsim.t, end))):
            r = eng.step_array(int(stamps[k]), fsim.readings[k])
            for e in r.events:
                if e.kind == ISOLATED:
                    if sid in e.sensors and iso_at is None:
                        iso_at = (e.stamp_ns - int(stamps[j0])) / 1e9
                    wrong += [s for s in e.sensors if s != sid]
        delay = iso_at
        must = must_isolate(fault, iso_limit)
        ok = not prefix and not wrong and (
            not must or (delay is not None and delay <= fault.bound))
        out.append({**base, "case": fname, "sensor": sid, "kind": fault.kind,
                    "magnitude": fault.sigmas * NOISE, "bound": fault.bound,
                    "isolation_delay": delay, "wrong": wrong, "must_isolate": must,
                    "isolation_limit": iso_limit,
                    "events": [e.to_json() for e in eng.events[len(prefix):]],
                    "false_alarms_before": len(prefix), "passed": bool(ok)})
    return out


def must_isolate(fault: FieldFault, isolation_limit: float) -> bool:
    """Whether the fault must be isolated within its bound: by then it is at least
    MUST_ISOLATE times the isolation limit of the directions tested (always with every
    parity direction; parity_dimensions can leave a sensor that the rest cannot tell apart,
    limit inf, which is then only to be detected, never wrongly isolated)."""
    size = fault.sigmas * NOISE * (fault.bound if fault.kind == "ramp" else 1.0)
    return size >= MUST_ISOLATE * isolation_limit


def field_tasks(quick: bool = False) -> list[tuple[str, str, str]]:
    """(geometry, errors, motion) of the field campaign; quick: the 30-minute drift on the
    dodecahedron only."""

    out = []
    for gname in GEOMETRIES:
        for errors in ERROR_LEVELS:
            for mname in MOTIONS:
                if mname == "drift30" and (errors != "x10" or
                                           (quick and gname != "dodecahedron6")):
                    continue  # the drift run is long: at the larger errors only
                out.append((gname, errors, mname))
    return out


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _isolated(c: dict[str, Any] | None) -> str:
    if c is None:
        return "-"
    d = c["isolation_delay"]
    who = c["sensor"] + ("" if not c["wrong"] else " + WRONG " + ",".join(c["wrong"]))
    return f"{who} {_fmt(d)} s" if d is not None else f"{who} NOT"


def format_field(cases: list[dict[str, Any]]) -> str:
    """A markdown table: one row per geometry, errors, motion and seed."""
    lines = ["| geometry | errors | motion | seed | calibrated (s) | healthy: alarms / excluded "
             "| MDF x: before the change / after it (max) / above 1.5 for (s) / at the end "
             "| step 20 σ: isolated after | ramp 5 σ/s: isolated after | pass |",
             "|" + "---|" * 10]
    by: dict[tuple[str, str, str, int], dict[str, dict[str, Any]]] = {}
    for c in cases:
        key = (c["geometry"], c["errors"], c["motion"], c.get("seed", 0))
        by.setdefault(key, {})[c["case"]] = c
    for (g, e, m, seed), cs in by.items():
        h = cs["healthy"]
        w = h["widening"]
        ok = all(c["passed"] for c in cs.values())
        lines.append(
            f"| {g} | {e} | {m} | {seed} | {_fmt(h['calibrated'])} | {h['alarms']} / "
            f"{', '.join(h['excluded']) or 'none'} | {_fmt(w['before_change_max'])} / "
            f"{_fmt(w['after_change_max'])} / {_fmt(w['above_1_5_for'], '.1f')} / "
            f"{_fmt(w['end_median'])} | {_isolated(cs.get('step'))} | "
            f"{_isolated(cs.get('ramp'))} | {'yes' if ok else 'NO'} |")
    return "\n".join(lines)


def drift_boundary(q: float = DRIFT, sigma: float = NOISE, rate_hz: float = RATE_HZ,
                   period: int = 10, window: int = 50, share: float = 0.5,
                   suspicion: float = 1e-3) -> dict[str, float]:
    """The slowest ramp the FDI isolates rather than tracks as drift (README's arithmetic).

    The filter tracks each bias as a random walk of density q from one parity measurement
    every `period` epochs (interval Δ); its steady state follows a ramp r with the lag
    r τ, τ = σ √Δ / q (a scalar random walk observed with noise σ every Δ). The lag is what
    reaches the window test, with the share (1 − A_jj) of the fault that parity sees; once it
    passes the suspicion level the filter stops learning and the ramp grows freely."""
    from scipy import stats

    dt = period / rate_hz
    tau = sigma * math.sqrt(dt) / q
    # the window-mean residual at which the window test reaches the suspicion level
    lag = math.sqrt(stats.chi2.isf(suspicion, 1)) * sigma / math.sqrt(window * share)
    return {"tau_s": tau, "suspicion_lag": lag, "slowest_ramp": lag / tau,
            "drift_over_tau": q * math.sqrt(tau)}
