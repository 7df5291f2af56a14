"""evaluate: the paper's experiments (a)–(e) by Monte Carlo over the FDI engine, against the
physical limit of a k-sample mean test.

    evaluate [--experiments a,b,c,d,e] [--runs N] [--seed S] --out DIR
             [--rate HZ] [--window K] [--false-alarm P] [--detection-probability P]
             [--horizon WINDOWS] [--jobs J]

No ROS: every run is the sensor model of eq. (16) (`simulate`) fed to `FdiEngine.step_array`.
Definitions the paper leaves out, all options:

* sample rate 200 Hz, window k = 50 (the engine's default), per-epoch false-alarm probability
  α = 1e-8 (the engine's default; the engine splits it between its window and snapshot
  tests, α/2 each);
* the minimum detectable fault (MDF) of a sensor is the smallest bias step whose probability
  of being detected within a horizon of 2 windows after its onset reaches 0.9; the isolation
  MDF the smallest whose probability of being *correctly isolated* (the engine's confirmed
  ``isolated`` event naming exactly that sensor) within the horizon does;
* noise σ = 6.871368e-08 rad/s (the paper's variance 1.55e-11 (°/s)²), the body rate nearly
  static: the Earth rate plus the paper's random walk g of eq. (18) with the same variance;
* faults start at 1.25 s (the paper's time) without sensor errors, at 3 s with them, after
  the compensation filter's start-up (about 1.7 s at 200 Hz).

The MDF is found by bisection on the fault size, per run, with common random numbers: a run
is one noise (and sensor-error) realisation, replayed with the fault added at every size, so
its detection is a monotone function of the size and bisection finds the run's critical
size. The smallest size at which the fraction of detecting runs reaches the probability is
then the ⌈pN⌉-th smallest critical size (the Monte Carlo detection probability at a size is
the fraction of runs whose critical size is below it). Each run's seed is derived from
(seed, experiment, stream, sensor or case, run) with numpy's SeedSequence, so results.json is
the same for the same seed whatever --jobs.

Physical limit (DESIGN.md): b_min,j = (z_{α'/2} + z_β) σ / √(k (1 − A_jj)), the smallest bias a
two-sided mean test of k samples along sensor j's own parity direction detects with
probability 1 − β at false-alarm probability α'; here α' = α/2, the engine's window test's
share. Lorden's bound on the mean detection delay: ln(ARL₀)/KL samples with
KL = b²(1 − A_jj)/(2σ²), ARL₀ ≥ 1/α.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import pickle
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from ..cli.common import check_writable, fail
from ..core.config import ConfigError
from ..core.engine import ISOLATED, FdiConfig, FdiEngine
from ..core.geometry import Geometry, cone5, dodecahedron6, projection
from ..sim.sensor_model import Motion, SensorErrors, simulate

PROG = "evaluate"
SIGMA = 6.871368e-08  # the paper's noise: variance 1.55e-11 (deg/s)^2, in rad/s
DEG = 180.0 / math.pi
T0_NS = 1_700_000_000_000_000_000
EXPERIMENTS = ("a", "b", "c", "d", "e")
#: the paper's sensor errors (section 5), in SI units
PAPER_ERRORS = {
    "misalignment_stddev": math.radians(0.018),  # 3.1416e-4 rad
    "scale_factor_stddev": 0.001,
    "bias_stddev": math.radians(0.00004),  # 6.9813e-7 rad/s
}
#: the paper's methods: parity design + decision test
METHODS: dict[str, dict[str, str]] = {
    "potter+glt": {"parity_design": "potter", "detector": "glt"},
    "optimal_robust+mvt": {"parity_design": "optimal_robust", "detector": "mvt"},
}
COMP_OFF = ", compensation off"
GLT_NAME, MVT_NAME = METHODS
#: the paper's minimum detectable faults, deg/s (section 5)
PAPER_MDF_DEG: dict[str, dict[str, list[float]]] = {
    "a": {"potter+glt": [3.6e-5, 3.6e-5, 3.9e-5, 2.7e-5, 9e-6, 3.9e-5]},
    "b": {"potter+glt": [3.1e-5, 2.3e-5, 2.3e-5, 2.5e-5, 2.2e-6],
          "optimal_robust+mvt": [2.6e-5, 2.4e-5, 2.4e-5, 2.6e-5, 2.2e-6]},
    "c": {"potter+glt": [3.1e-5, 1.5e-5, 1.6e-5, 1.6e-5, 1.9e-5, 2.2e-5],
          "optimal_robust+mvt": [3.0e-5, 6.0e-6, 8.0e-6, 1.9e-5, 1.9e-6, 6.0e-6]},
}
#: the paper's GLT isolation functions DFI_1..6 ((deg/s)^2 as printed), cases (d) and (e)
PAPER_DFI: dict[str, list[float]] = {
    "d": [3.36065e-10, 1.73196e-10, 6.81251e-11, 1.25699e-10, 2.59862e-11, 1.06689e-11],
    "e": [9.64598e-11, 7.56961e-13, 1.93368e-10, 7.01055e-11, 3.11012e-12, 2.41300e-10],
}
#: the cases (d) and (e): faulty sensors and their bias steps, in units of σ (for (e): 40σ and
#: 32σ; equal magnitudes are truly ambiguous with {gyro_2, gyro_6} on this array)
CASES: dict[str, tuple[tuple[str, ...], tuple[float, ...]]] = {
    "d": (("gyro_1",), (20.0,)),
    "e": (("gyro_1", "gyro_4"), (40.0, 32.0)),
}
#: fault sizes (σ of the first faulty sensor, the others scaled as in CASES) of the isolation
#: curves; they include the sizes of CASES
ISOLATION_SIZES: dict[str, tuple[float, ...]] = {
    "d": (1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 5.0, 7.0, 10.0, 20.0),
    "e": (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0),
}
#: fault sizes (σ) of the detection-delay curve, gyro_1 of the dodecahedron
DELAY_SIZES = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 15.0, 20.0)
DELAY_CAP_WINDOWS = 40  # a run without detection after this many windows is censored
OUTCOMES = ("correct", "wrong", "ambiguous", "incomplete", "undecided", "missed")
# seed streams
_MDF, _DELAY, _ISO, _EXAMPLE = 1, 2, 3, 4
BISECTION_TOLERANCE = 0.002  # of the physical limit
BRACKET_LIMIT = 256.0  # give up above this many times the physical limit


@dataclass(frozen=True)
class Settings:
    """The definitions the paper leaves out, and the Monte Carlo's size and seed."""

    rate_hz: float = 200.0
    window: int = 50
    false_alarm: float = 1e-8
    detection_probability: float = 0.9
    horizon_windows: float = 2.0
    runs: int = 100
    seed: int = 0
    sigma: float = SIGMA

    @property
    def horizon(self) -> int:
        """Epochs after the onset in which a detection or isolation counts."""
        return max(1, int(round(self.horizon_windows * self.window)))

    @property
    def rate_process_noise(self) -> float:
        """The random walk g of eq. (18) as a density: σ_g √rate, σ_g = σ per sample."""
        return self.sigma * math.sqrt(self.rate_hz)


@dataclass(frozen=True)
class Experiment:
    """One of (a)–(c): a geometry, the sensor errors, when the fault starts, the methods."""

    key: str
    title: str
    geometry: str
    errors: bool
    fault_start: float
    variants: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]


def _variants(compensation: Sequence[str]) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    out = []
    for comp in compensation:
        for name, params in METHODS.items():
            extra = {"compensation": comp} if comp != "auto" else {}
            suffix = COMP_OFF if comp == "off" else ""
            out.append((name + suffix, tuple(sorted({**params, **extra}.items()))))
    return tuple(out)


MDF_EXPERIMENTS: dict[str, Experiment] = {
    "a": Experiment("a", "six gyros (dodecahedron), no sensor errors", "dodecahedron6", False,
                    1.25, _variants(["auto"])),
    "b": Experiment("b", "five gyros on a cone, no sensor errors", "cone5", False, 1.25,
                    _variants(["auto"])),
    "c": Experiment("c", "six gyros with the paper's sensor errors, compensation on and off",
                    "dodecahedron6", True, 3.0, _variants(["on", "off"])),
}
CASE_GEOMETRY = "dodecahedron6"
CASE_FAULT_START = 1.25


# ------------------------------------------------------------------------------- the model
@functools.cache
def geometry(name: str) -> Geometry:
    ids, H = {"dodecahedron6": dodecahedron6, "cone5": cone5}[name]()
    return Geometry.from_parameters(ids, H.ravel())


def physical_limit(settings: Settings, visibility: np.ndarray) -> np.ndarray:
    """b_min,j = (z_{α'/2} + z_β) σ / √(k (1 − A_jj)) with α' = α/2 (the window test's share),
    β = 1 − detection probability (DESIGN.md)."""
    alpha = settings.false_alarm / 2.0
    z = stats.norm.isf(alpha / 2.0) + stats.norm.isf(1.0 - settings.detection_probability)
    return z * settings.sigma / np.sqrt(settings.window * np.asarray(visibility))


def isolation_visibility(geom: Geometry) -> np.ndarray:
    """Per sensor j, min over i ≠ j of 1 − A⁽⁻ⁱ⁾_jj: the share of j's fault seen by the weakest
    leave-one-out test that must reject for MVT to isolate j (A⁽⁻ⁱ⁾ without sensor i)."""
    n = geom.n
    out = np.full(n, np.inf)
    for i in range(n):
        keep = [k for k in range(n) if k != i]
        vis = 1.0 - np.diag(projection(geom.H[keep]))
        for jj, j in enumerate(keep):
            out[j] = min(out[j], vis[jj])
    return out


def lorden_bound(settings: Settings, size: float, visibility: float) -> float:
    """ln(ARL₀)/KL samples, KL = b²(1 − A_jj)/(2σ²) per sample, ARL₀ = 1/α."""
    kl = size * size * visibility / (2.0 * settings.sigma**2)
    return math.log(1.0 / settings.false_alarm) / kl


@functools.cache
def _config(settings: Settings, geometry_name: str, errors: bool,
            params: tuple[tuple[str, Any], ...]) -> FdiConfig:
    geom = geometry(geometry_name)
    p: dict[str, Any] = {
        "sensor_ids": list(geom.sensor_ids), "sensor_axes": geom.flat_axes(),
        "noise_stddev": settings.sigma, "window": settings.window,
        "false_alarm_probability": settings.false_alarm,
    }
    if errors:
        p.update(PAPER_ERRORS)
        p["rate_process_noise"] = settings.rate_process_noise
    p.update(dict(params))
    return FdiConfig.from_parameters(p)


def run_seed(
    settings: Settings, key: str, stream: int, item: int, run: int
) -> np.random.SeedSequence:
    """The seed of one run: (seed, experiment, stream, sensor or case, run index)."""
    return np.random.SeedSequence([settings.seed, ord(key), stream, item, run])


def _readings(settings: Settings, geometry_name: str, errors: bool, duration: float,
              seed: np.random.SeedSequence) -> np.ndarray:
    """A fault-free run of eq. (16): Earth rate plus the paper's random walk g (eq. (18))."""
    geom = geometry(geometry_name)
    s_err, s_walk, s_noise = seed.spawn(3)
    err = (SensorErrors.draw(geom.n, np.random.default_rng(s_err), **PAPER_ERRORS) if errors
           else SensorErrors.none(geom.n))
    n = int(round(duration * settings.rate_hz))
    t = np.arange(n) / settings.rate_hz
    walk = np.cumsum(np.random.default_rng(s_walk).normal(0.0, settings.sigma, (n, 3)), axis=0)
    motion = Motion("recording", recording=(t, walk))
    sim = simulate(geom, rate_hz=settings.rate_hz, duration=duration, noise_stddev=settings.sigma,
                   errors=err, motion=motion, rng=np.random.default_rng(s_noise))
    return sim.readings


def _stamp(settings: Settings, j: int) -> int:
    return T0_NS + int(round(j * 1e9 / settings.rate_hz))


class Run:
    """One noise realisation through one engine: the engine is run to the fault's onset once
    and then restarted from that state for every fault size tried."""

    def __init__(self, settings: Settings, config: FdiConfig, readings: np.ndarray,
                 onset: int) -> None:
        self.settings = settings
        self.readings = readings
        self.onset = onset
        engine = FdiEngine(config)
        for j in range(onset):
            engine.step_array(_stamp(settings, j), readings[j])
        #: the engine raised an alarm before the fault
        self.false_alarm = bool(engine.events)
        #: the compensation filter was still starting up at the onset
        self.calibrating = engine.calibrating
        self._state = pickle.dumps(engine)

    def engine(self) -> FdiEngine:
        return pickle.loads(self._state)

    def steps(self, fault: np.ndarray, epochs: int) -> Iterable[tuple[int, FdiEngine, Any]]:
        """(epochs since onset, engine, result) with the bias steps `fault` (rad/s per sensor)
        added from the onset on, for at most `epochs` epochs."""
        engine = self.engine()
        stop = min(self.onset + epochs, self.readings.shape[0])
        for j in range(self.onset, stop):
            res = engine.step_array(_stamp(self.settings, j), self.readings[j] + fault)
            yield j - self.onset, engine, res

    def detected_within(self, fault: np.ndarray, epochs: int) -> int | None:
        """Epochs since onset of the first detection (test rejects), or None."""
        for i, engine, _ in self.steps(fault, epochs):
            if engine.last_decision.detected:
                return i
        return None

    def isolated_within(self, fault: np.ndarray, faulty: tuple[str, ...], epochs: int) -> bool:
        """Whether the first isolation within `epochs` names exactly the faulty sensors."""
        for _, _, res in self.steps(fault, epochs):
            for ev in res.events:
                if ev.kind == ISOLATED:
                    return ev.sensors == faulty
        return False

    def outcome(self, fault: np.ndarray, faulty: tuple[str, ...], epochs: int
                ) -> tuple[str, tuple[str, ...]]:
        """What the engine made of the fault by the end of the horizon (one of OUTCOMES),
        and the sensors of its first isolation (empty if none)."""
        truth = set(faulty)
        detected = ambiguous = False
        first: tuple[str, ...] = ()
        engine = None
        for _, engine, res in self.steps(fault, epochs):
            detected |= engine.last_decision.detected
            for ev in res.events:
                ambiguous |= ev.kind == "ambiguous"
                if ev.kind == ISOLATED and not first:
                    first = ev.sensors
            excluded = set(engine.excluded_ids)
            if excluded - truth:
                return "wrong", first  # a healthy sensor excluded: final
            if excluded == truth:
                return "correct", first
        excluded = set(engine.excluded_ids) if engine is not None else set()
        if excluded:
            return "incomplete", first
        if ambiguous:
            return "ambiguous", first
        return ("undecided" if detected else "missed"), first


def critical_size(detects: Callable[[float], bool], scale: float) -> float:
    """Smallest size (to BISECTION_TOLERANCE × scale) at which `detects` holds, by bisection;
    0 when it holds without a fault, inf when not even at BRACKET_LIMIT × scale."""
    if detects(0.0):
        return 0.0
    lo, hi = 0.0, 2.0 * scale
    while not detects(hi):
        lo, hi = hi, 2.0 * hi
        if hi > BRACKET_LIMIT * scale:
            return math.inf
    while hi - lo > BISECTION_TOLERANCE * scale:
        mid = 0.5 * (lo + hi)
        if detects(mid):
            hi = mid
        else:
            lo = mid
    return hi


# ------------------------------------------------------------------------------ the tasks
def mdf_task(settings: Settings, key: str, sensor: int, run: int) -> dict[str, Any]:
    """One run of experiment `key` with a fault on `sensor`: every method's critical sizes
    for detection and for correct isolation within the horizon."""
    exp = MDF_EXPERIMENTS[key]
    geom = geometry(exp.geometry)
    onset = int(math.ceil(exp.fault_start * settings.rate_hz - 1e-9))
    readings = _readings(settings, exp.geometry, exp.errors,
                         (onset + settings.horizon) / settings.rate_hz,
                         run_seed(settings, key, _MDF, sensor, run))
    limit = float(physical_limit(settings, geom.fault_visibility)[sensor])
    faulty = (geom.sensor_ids[sensor],)
    unit = np.zeros(geom.n)
    unit[sensor] = 1.0
    out: dict[str, Any] = {}
    for name, params in exp.variants:
        r = Run(settings, _config(settings, exp.geometry, exp.errors, params), readings, onset)
        if r.false_alarm:
            out[name] = {"false_alarm": True, "calibrating": r.calibrating,
                         "detection": None, "isolation": None}
            continue
        det = critical_size(lambda b, r=r: r.detected_within(b * unit, settings.horizon)
                            is not None, limit)
        iso = critical_size(lambda b, r=r: r.isolated_within(b * unit, faulty, settings.horizon),
                            limit)
        out[name] = {"false_alarm": False, "calibrating": r.calibrating, "detection": det,
                     "isolation": iso}
    return out


def delay_task(settings: Settings, run: int) -> list[int | None]:
    """Detection delay (samples of fault seen, including the detecting one) of a bias step on
    gyro_1 of the dodecahedron for each of DELAY_SIZES; None: not within the cap."""
    onset = int(math.ceil(CASE_FAULT_START * settings.rate_hz - 1e-9))
    cap = DELAY_CAP_WINDOWS * settings.window
    readings = _readings(settings, CASE_GEOMETRY, False, (onset + cap) / settings.rate_hz,
                         run_seed(settings, "a", _DELAY, 0, run))
    r = Run(settings, _config(settings, CASE_GEOMETRY, False, ()), readings, onset)
    unit = np.zeros(readings.shape[1])
    unit[0] = settings.sigma
    out: list[int | None] = []
    for size in DELAY_SIZES:
        i = r.detected_within(size * unit, cap)
        out.append(None if i is None else i + 1)
    return out


def _case_fault(key: str, size: float, settings: Settings) -> np.ndarray:
    geom = geometry(CASE_GEOMETRY)
    sensors, rel = CASES[key]
    fault = np.zeros(geom.n)
    for sid, m in zip(sensors, rel, strict=True):
        fault[geom.index(sid)] = size * (m / rel[0]) * settings.sigma
    return fault


def isolation_task(settings: Settings, key: str, run: int
                   ) -> dict[str, list[tuple[str, tuple[str, ...]]]]:
    """(outcome, first isolated sensors) per method and size of ISOLATION_SIZES for case
    `key` ('d' or 'e')."""
    onset = int(math.ceil(CASE_FAULT_START * settings.rate_hz - 1e-9))
    readings = _readings(settings, CASE_GEOMETRY, False,
                         (onset + settings.horizon) / settings.rate_hz,
                         run_seed(settings, key, _ISO, 0, run))
    faulty = CASES[key][0]
    out: dict[str, list[tuple[str, tuple[str, ...]]]] = {}
    for name, params in METHODS.items():
        r = Run(settings, _config(settings, CASE_GEOMETRY, False, tuple(sorted(params.items()))),
                readings, onset)
        out[name] = [r.outcome(_case_fault(key, s, settings), faulty, settings.horizon)
                     for s in ISOLATION_SIZES[key]]
    return out


def example_task(settings: Settings, key: str) -> dict[str, Any]:
    """Case (d) or (e), one seeded run: what each method isolates, GLT's DFI_j at its
    isolation epoch, and the MVT test statistics over time (the paper's figures 1–4; for
    these the engine is kept from excluding, confirm_epochs huge, so the curves go on)."""
    geom = geometry(CASE_GEOMETRY)
    onset = int(math.ceil(CASE_FAULT_START * settings.rate_hz - 1e-9))
    span = 3 * settings.window
    readings = _readings(settings, CASE_GEOMETRY, False, (onset + span) / settings.rate_hz,
                         run_seed(settings, key, _EXAMPLE, 0, 0))
    faulty = CASES[key][0]
    fault = _case_fault(key, CASES[key][1][0], settings)
    out: dict[str, Any] = {"isolated": {}, "isolated_at": {}, "excluded": {}}
    for name, params in METHODS.items():
        r = Run(settings, _config(settings, CASE_GEOMETRY, False, tuple(sorted(params.items()))),
                readings, onset)
        engine = r.engine()
        first: tuple[str, ...] | None = None
        for i in range(settings.horizon):
            j = onset + i
            bank = engine.bank  # the hypotheses this epoch is tested with
            res = engine.step_array(_stamp(settings, j), readings[j] + fault)
            iso = [ev for ev in res.events if ev.kind == ISOLATED]
            if iso and first is None:
                first = iso[0].sensors
                out["isolated_at"][name] = i
                if name == "potter+glt":
                    window = bool(engine.last_statistics[0] > bank.thresholds[0])
                    out["dfi_test"] = "window" if window else "snapshot"
                    out["dfi"] = [float(x) for x in engine.last_dfi]
        out["isolated"][name] = list(first) if first is not None else []
        out["excluded"][name] = list(engine.excluded_ids)
    # the MVT curves: leave-one-out (d) or leave-two-out (e) statistics without latching
    params = tuple(sorted({**METHODS["optimal_robust+mvt"], "confirm_epochs": 100000}.items()))
    cfg = _config(settings, CASE_GEOMETRY, False, params)
    engine = FdiEngine(cfg)
    start = max(0, onset - settings.window)
    size = len(faulty)
    names = [h for h in engine.bank.hypotheses if len(h) == size]
    sel = [engine.bank.hypotheses.index(h) for h in names]
    series = []
    for j in range(onset + span):
        engine.step_array(_stamp(settings, j), readings[j] + (fault if j >= onset else 0.0))
        if j >= start:
            series.append([float(engine.last_statistics[i]) for i in sel])
    out["curves"] = {
        "t": [(j - onset) / settings.rate_hz for j in range(start, onset + span)],
        "hypotheses": ["+".join(geom.sensor_ids[i] for i in h) for h in names],
        "statistics": np.array(series).T.tolist(),
        "threshold": float(engine.bank.thresholds[sel[0]]),
    }
    return out


def _run(settings: Settings, task: tuple[Any, ...]) -> Any:
    kind, *args = task
    if kind == "mdf":
        return mdf_task(settings, *args)
    if kind == "delay":
        return delay_task(settings, *args)
    if kind == "isolation":
        return isolation_task(settings, *args)
    if kind == "example":
        return example_task(settings, *args)
    raise ValueError(kind)


def tasks_for(settings: Settings, experiments: Sequence[str]) -> list[tuple[Any, ...]]:
    """All the work, heaviest first (for an even load over the workers)."""
    tasks: list[tuple[Any, ...]] = []
    for key in ("c", "a", "b"):
        if key in experiments:
            n = geometry(MDF_EXPERIMENTS[key].geometry).n
            tasks += [("mdf", key, s, r) for r in range(settings.runs) for s in range(n)]
    if "a" in experiments:
        tasks += [("delay", r) for r in range(settings.runs)]
    for key in ("d", "e"):
        if key in experiments:
            tasks += [("isolation", key, r) for r in range(settings.runs)]
            tasks.append(("example", key))
    return tasks


def execute(settings: Settings, tasks: Sequence[tuple[Any, ...]], jobs: int,
            progress: bool = True) -> list[Any]:
    """Run the tasks on `jobs` processes (in this one for 1), results in task order."""
    from tqdm import tqdm

    fn = functools.partial(_run, settings)
    bar = tqdm(total=len(tasks), desc=PROG, unit="run", disable=not progress, file=sys.stderr,
               smoothing=0.05)
    out: list[Any] = []
    try:
        if jobs <= 1:
            for t in tasks:
                out.append(fn(t))
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                for res in pool.map(fn, tasks, chunksize=1):
                    out.append(res)
                    bar.update()
    finally:
        bar.close()
    return out


# ---------------------------------------------------------------------------- aggregation
def quantile_size(sizes: Sequence[float], p: float) -> float:
    """Smallest size at which the fraction of runs with critical size ≤ it reaches p."""
    s = sorted(sizes)
    if not s:
        return math.nan
    return s[max(0, math.ceil(p * len(s) - 1e-9) - 1)]


def quantile_interval(sizes: Sequence[float], p: float, level: float = 0.9) -> tuple[float, float]:
    """Distribution-free interval of the p-quantile from order statistics (binomial ranks)."""
    s = sorted(sizes)
    n = len(s)
    if not n:
        return math.nan, math.nan
    lo = int(stats.binom.ppf((1 - level) / 2, n, p))
    hi = int(stats.binom.ppf((1 + level) / 2, n, p)) + 1
    return s[max(0, min(n - 1, lo - 1))], s[max(0, min(n - 1, hi - 1))]


def _num(x: float) -> float | None:
    """JSON-friendly: None for inf and NaN (no such size), else a float at 6 digits."""
    return None if not math.isfinite(x) else float(f"{x:.6g}")


def aggregate_mdf(settings: Settings, key: str, rows: dict[tuple[int, int], dict[str, Any]]
                  ) -> dict[str, Any]:
    exp = MDF_EXPERIMENTS[key]
    geom = geometry(exp.geometry)
    vis = geom.fault_visibility
    limit = physical_limit(settings, vis)
    iso_vis = isolation_visibility(geom)
    iso_limit = physical_limit(settings, iso_vis)
    p = settings.detection_probability
    names = [name for name, _ in exp.variants]
    mdf: dict[str, list[float | None]] = {}
    iso: dict[str, list[float | None]] = {}
    interval: dict[str, list[list[float | None]]] = {}
    ratio: dict[str, list[float | None]] = {}
    iso_ratio: dict[str, list[float | None]] = {}
    false_alarms: dict[str, float] = {}
    calibrating: dict[str, float] = {}
    for name in names:
        mdf[name], iso[name], interval[name], ratio[name], iso_ratio[name] = [], [], [], [], []
        fa = cal = total = 0
        for s in range(geom.n):
            runs = [rows[(s, r)][name] for r in range(settings.runs)]
            total += len(runs)
            fa += sum(x["false_alarm"] for x in runs)
            cal += sum(bool(x["calibrating"]) for x in runs)
            good = [x for x in runs if not x["false_alarm"]]
            d = quantile_size([x["detection"] for x in good], p)
            i = quantile_size([x["isolation"] for x in good], p)
            mdf[name].append(_num(d))
            iso[name].append(_num(i))
            interval[name].append([_num(v) for v in
                                   quantile_interval([x["detection"] for x in good], p)])
            ratio[name].append(_num(d / limit[s]))
            iso_ratio[name].append(_num(i / iso_limit[s]))
        false_alarms[name] = fa / total
        calibrating[name] = cal / total
    return {
        "title": exp.title,
        "geometry": exp.geometry,
        "sensor_ids": list(geom.sensor_ids),
        "units": "rad/s",
        "sensor_errors": dict(PAPER_ERRORS) if exp.errors else None,
        "fault_start_s": exp.fault_start,
        "runs": settings.runs,
        "fault_visibility": [_num(v) for v in vis],
        "mdf": {**mdf, "limit": [_num(v) for v in limit]},
        "isolation_mdf": {**iso, "limit": [_num(v) for v in iso_limit]},
        "ratio": ratio,
        "isolation_visibility": [_num(v) for v in iso_vis],
        "isolation_ratio": iso_ratio,
        "mdf_interval_90": interval,
        "false_alarm_before_fault": false_alarms,
        "calibrating_at_fault": calibrating,
        "paper_mdf_deg_s": PAPER_MDF_DEG.get(key, {}),
    }


def aggregate_delay(settings: Settings, rows: list[list[int | None]]) -> dict[str, Any]:
    vis = float(geometry(CASE_GEOMETRY).fault_visibility[0])
    mean, frac, med = [], [], []
    for i in range(len(DELAY_SIZES)):
        d = [r[i] for r in rows if r[i] is not None]
        frac.append(len(d) / len(rows))
        mean.append(_num(float(np.mean(d))) if d else None)
        med.append(_num(float(np.median(d))) if d else None)
    return {
        "sensor": geometry(CASE_GEOMETRY).sensor_ids[0],
        "detector": "optimal_robust+mvt (GLT's detection test is the same)",
        "sizes": [_num(s * settings.sigma) for s in DELAY_SIZES],
        "sizes_sigma": list(DELAY_SIZES),
        "mean_delay_samples": mean,
        "median_delay_samples": med,
        "detected_fraction": frac,
        "cap_samples": DELAY_CAP_WINDOWS * settings.window,
        "lorden_bound_samples": [_num(lorden_bound(settings, s * settings.sigma, vis))
                                 for s in DELAY_SIZES],
        "arl0_samples": 1.0 / settings.false_alarm,
    }


def aggregate_case(settings: Settings, key: str,
                   rows: list[dict[str, list[tuple[str, tuple[str, ...]]]]],
                   example: dict[str, Any]) -> dict[str, Any]:
    geom = geometry(CASE_GEOMETRY)
    sensors, rel = CASES[key]
    sizes = ISOLATION_SIZES[key]
    curve: dict[str, Any] = {"sizes": [_num(s * settings.sigma) for s in sizes],
                             "sizes_sigma": list(sizes)}
    at = sizes.index(rel[0])
    rates: dict[str, dict[str, float]] = {}
    firsts: dict[str, dict[str, int]] = {}
    for name in METHODS:
        curve[name] = {o: [sum(r[name][i][0] == o for r in rows) / len(rows)
                           for i in range(len(sizes))] for o in OUTCOMES}
        rates[name] = {o: curve[name][o][at] for o in OUTCOMES}
        counts: dict[str, int] = {}
        for r in rows:
            label = "+".join(r[name][at][1]) or "none"
            counts[label] = counts.get(label, 0) + 1
        firsts[name] = dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
    dfi = example.get("dfi", [])
    k = settings.window if example.get("dfi_test") == "window" else 1
    return {
        "title": ("one faulty gyro (sensor 1)" if key == "d"
                  else "gyros 1 and 4 faulty together"),
        "geometry": CASE_GEOMETRY,
        "sensor_ids": list(geom.sensor_ids),
        "units": "rad/s",
        "faulty": list(sensors),
        "magnitudes": [_num(m * settings.sigma) for m in rel],
        "magnitudes_sigma": list(rel),
        "fault_start_s": CASE_FAULT_START,
        "isolated": example["isolated"],
        "isolated_after_samples": {n: v + 1 for n, v in example["isolated_at"].items()},
        "excluded_after_horizon": example["excluded"],
        "glt_dfi": [_num(x) for x in dfi],
        "glt_dfi_test": example.get("dfi_test"),
        "glt_dfi_deg2_s2": [_num(x * settings.sigma**2 / k * DEG**2) for x in dfi],
        "paper_dfi": PAPER_DFI[key],
        "runs": settings.runs,
        "outcome_rates": rates,
        "first_isolated_counts": firsts,
        "isolation_curve": curve,
        "curves": example["curves"],
    }


def evaluate(settings: Settings, experiments: Sequence[str], jobs: int = 1,
             progress: bool = True) -> dict[str, Any]:
    """Run the experiments; the results.json document."""
    tasks = tasks_for(settings, experiments)
    results = execute(settings, tasks, jobs, progress)
    by: dict[tuple[Any, ...], Any] = {tuple(t): r for t, r in zip(tasks, results, strict=True)}
    out: dict[str, Any] = {"settings": settings_json(settings)}
    for key in experiments:
        if key in MDF_EXPERIMENTS:
            n = geometry(MDF_EXPERIMENTS[key].geometry).n
            rows = {(s, r): by[("mdf", key, s, r)] for s in range(n) for r in range(settings.runs)}
            out[key] = aggregate_mdf(settings, key, rows)
            if key == "a":
                out[key]["delay"] = aggregate_delay(
                    settings, [by[("delay", r)] for r in range(settings.runs)])
        else:
            rows_c = [by[("isolation", key, r)] for r in range(settings.runs)]
            out[key] = aggregate_case(settings, key, rows_c, by[("example", key)])
    return out


def settings_json(settings: Settings) -> dict[str, Any]:
    d = asdict(settings)
    d.update({
        "horizon_samples": settings.horizon,
        "window_test_false_alarm": settings.false_alarm / 2.0,
        "physical_limit": "b_min = (z_{a/2} + z_b) sigma / sqrt(k (1 - A_jj)), a = "
                          "false_alarm/2 (the window test's share), b = 1 - detection_probability",
        "motion": "Earth rate (45 deg latitude) plus a random walk of sigma per sample (eq. 18)",
        "rate_process_noise": settings.rate_process_noise,
        "mdf_definition": "smallest bias step detected within the horizon with the detection "
                          "probability (isolation_mdf: correctly isolated), bisection per run "
                          "with common random numbers",
    })
    return d


# ------------------------------------------------------------------------------- outputs
def _e(x: float | None) -> str:
    return "—" if x is None else f"{x:.3g}"


def _r(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def markdown(doc: dict[str, Any]) -> str:
    """results.md: the tables, ready to paste in the README."""
    st = doc["settings"]
    sig = st["sigma"]
    lines = [
        "# FDI evaluation: the paper's experiments (a)–(e)",
        "",
        f"Monte Carlo over the engine: {st['runs']} runs per sensor (seed {st['seed']}), "
        f"{st['rate_hz']:g} Hz, window k = {st['window']}, per-epoch false-alarm probability "
        f"α = {st['false_alarm']:g} (window and snapshot tests α/2 each), noise σ = {sig:g} rad/s "
        f"({sig * DEG:.3g} °/s). MDF: the smallest bias step detected (isolation MDF: correctly "
        f"isolated) within {st['horizon_samples']} samples ({st['horizon_windows']:g} windows) "
        f"after its onset with probability {st['detection_probability']:g}, found by bisection "
        "per run with common random numbers. Limit: b_min = (z_{α'/2} + z_β) σ / √(k(1 − A_jj)) "
        f"with α' = α/2 = {st['window_test_false_alarm']:g} (the window test's share), "
        f"β = {1 - st['detection_probability']:.2g}. Ratio: MDF / limit.",
        "",
        f"Reproduce: `{command(doc)}` (any `--jobs`: the same numbers).",
        "",
    ]
    for key in ("a", "b", "c"):
        if key in doc:
            lines += _mdf_section(key, doc[key])
    for key in ("d", "e"):
        if key in doc:
            lines += _isolation_section(key, doc[key])
    return "\n".join(lines) + "\n"


def _mdf_section(key: str, r: dict[str, Any]) -> list[str]:
    """Experiments (a)–(c): the minimum detectable and isolable faults against the limits,
    the paper's numbers, and the detection delay where it was measured."""
    lines: list[str] = []
    ids = r["sensor_ids"]
    methods = [m for m in r["mdf"] if m != "limit"]
    lines += [f"## ({key}) {r['title']}", ""]
    if r["sensor_errors"]:
        lines += [
            f"Sensor errors drawn per run: misalignment 1σ "
            f"{r['sensor_errors']['misalignment_stddev']:.5g} rad, scale factor 1σ "
            f"{r['sensor_errors']['scale_factor_stddev']:g}, bias 1σ "
            f"{r['sensor_errors']['bias_stddev']:.5g} rad/s; fault at "
            f"{r['fault_start_s']:g} s (after the compensation filter's start-up).", ""]
    head = ["sensor", "1 − A_jj", "limit"] + [f"{m} (ratio)" for m in methods]
    lines += ["Minimum detectable faults (detection within the horizon), rad/s:", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for j, sid in enumerate(ids):
        row = [sid, f"{r['fault_visibility'][j]:.3f}", _e(r["mdf"]["limit"][j])]
        row += [f"{_e(r['mdf'][m][j])} ({_r(r['ratio'][m][j])})" for m in methods]
        lines.append("| " + " | ".join(row) + " |")
    head = ["sensor", "weakest 1 − A⁽⁻ⁱ⁾_jj", "isolation limit"] + [
        f"{m} (ratio)" for m in methods]
    lines += ["", "Isolation MDF (the engine's `isolated` event names the sensor within the "
              "horizon), rad/s, beside the limit of the weakest leave-one-out test that "
              "must reject for MVT to isolate it:", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for j, sid in enumerate(ids):
        row = [sid, f"{r['isolation_visibility'][j]:.3f}",
               _e(r["isolation_mdf"]["limit"][j])]
        row += [f"{_e(r['isolation_mdf'][m][j])} ({_r(r['isolation_ratio'][m][j])})"
                for m in methods]
        lines.append("| " + " | ".join(row) + " |")
    fa = [f"{m}: {100 * v:.0f} %" for m, v in r["false_alarm_before_fault"].items() if v]
    if fa:
        lines += ["", "False alarm before the fault (runs): " + "; ".join(fa) + ". Those "
                  "runs have no MDF (— where all do)."]
    paper = r["paper_mdf_deg_s"]
    head2 = ["sensor", "limit"] + [f"{m}" for m in methods if COMP_OFF not in m] + [
        f"paper {m}" for m in paper]
    lines += ["", "The same in °/s, beside the paper's numbers:", "",
              "| " + " | ".join(head2) + " |", "|" + "---|" * len(head2)]
    for j, sid in enumerate(ids):
        row = [sid, _deg(r["mdf"]["limit"][j])]
        row += [_deg(r["mdf"][m][j]) for m in methods if COMP_OFF not in m]
        row += [f"{paper[m][j]:.2g}" for m in paper]
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    if "delay" in r:
        lines += _delay_table(r["delay"])
    return lines


def _delay_table(d: dict[str, Any]) -> list[str]:
    """The detection delay against Lorden's bound, per fault size."""
    lines = [f"### Detection delay, bias step on {d['sensor']} ({d['detector']})", "",
             f"Mean delay in samples (including the detecting one) against Lorden's "
             f"bound ln(ARL₀)/KL, KL = b²(1 − A_jj)/(2σ²), ARL₀ = 1/α = "
             f"{d['arl0_samples']:.3g} samples; runs without detection within "
             f"{d['cap_samples']} samples are left out of the mean.", "",
             "| size (σ) | size (rad/s) | mean delay | median | Lorden bound | "
             "detected |", "|---|---|---|---|---|---|"]
    for i, s in enumerate(d["sizes_sigma"]):
        lines.append(
            f"| {s:g} | {_e(d['sizes'][i])} | {_e(d['mean_delay_samples'][i])} | "
            f"{_e(d['median_delay_samples'][i])} | {_e(d['lorden_bound_samples'][i])} | "
            f"{100 * d['detected_fraction'][i]:.0f} % |")
    lines.append("")
    return lines


def _isolation_section(key: str, r: dict[str, Any]) -> list[str]:
    """Experiments (d) and (e): one seeded run and the outcome rates of every method."""
    mags = ", ".join(f"{s} {m:.4g} rad/s ({ms:g}σ)" for s, m, ms in
                     zip(r["faulty"], r["magnitudes"], r["magnitudes_sigma"], strict=True))
    lines = [f"## ({key}) {r['title']}", "",
              f"Bias steps at {r['fault_start_s']:g} s: {mags}. One seeded run "
              f"(isolated: the first `isolated` event within the horizon), and the outcome "
              f"over {r['runs']} runs at the end of the horizon:", "",
              "| method | isolated (run 0) | after samples | correct | wrong | ambiguous | "
              "other | first isolation over the runs |", "|---|---|---|---|---|---|---|---|"]
    for m in METHODS:
        o = r["outcome_rates"][m]
        other = o["incomplete"] + o["undecided"] + o["missed"]
        lines.append(
            f"| {m} | {', '.join(r['isolated'][m]) or 'none'} | "
            f"{r['isolated_after_samples'].get(m, '—')} | {100 * o['correct']:.0f} % | "
            f"{100 * o['wrong']:.0f} % | {100 * o['ambiguous']:.0f} % | {100 * other:.0f} % | "
            + ", ".join(f"{s} ×{c}" for s, c in r["first_isolated_counts"][m].items())
            + " |")
    if r["glt_dfi"]:
        k = "k = window" if r["glt_dfi_test"] == "window" else "k = 1, the snapshot test"
        lines += ["", f"GLT's isolation functions at its isolation epoch ({k}): DFI_j = "
                  "k (v_jᵀp̄)²/(σ² v_jᵀv_j), and (v_jᵀp̄)²/(v_jᵀv_j) in (°/s)² beside the "
                  "paper's:", "", "| sensor | DFI | (°/s)² | paper (°/s)² |",
                  "|---|---|---|---|"]
        for j, sid in enumerate(r["sensor_ids"]):
            lines.append(f"| {sid} | {_e(r['glt_dfi'][j])} | "
                         f"{_e(r['glt_dfi_deg2_s2'][j])} | {r['paper_dfi'][j]:.3g} |")
    lines.append("")
    return lines


def command(doc: dict[str, Any]) -> str:
    """The evaluate command line that makes `doc` (options at their defaults left out)."""
    st = doc["settings"]
    default = Settings()
    args = ["evaluate"]
    exps = [k for k in EXPERIMENTS if k in doc]
    if exps != list(EXPERIMENTS):
        args += ["--experiments", ",".join(exps)]
    args += ["--runs", str(st["runs"]), "--seed", str(st["seed"])]
    for opt, field in (("--rate", "rate_hz"), ("--window", "window"),
                       ("--false-alarm", "false_alarm"),
                       ("--detection-probability", "detection_probability"),
                       ("--horizon", "horizon_windows")):
        if st[field] != getattr(default, field):
            args += [opt, f"{st[field]:g}"]
    return " ".join(args + ["--out", "DIR"])


def _deg(x: float | None) -> str:
    return "—" if x is None else f"{x * DEG:.2g}"


def figures(doc: dict[str, Any], out: Path) -> list[Path]:
    """PNG figures (matplotlib, Agg backend): the MDFs and the delay of (a)–(c), the
    isolation probabilities and curves of (d) and (e)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        path = out / name
        fig.savefig(path, dpi=110, bbox_inches="tight", metadata={"Software": None})
        plt.close(fig)
        written.append(path)

    for key in ("a", "b", "c"):
        if key in doc:
            save(_mdf_figure(plt, doc, key), f"mdf_{key}.png")
            if "delay" in doc[key]:
                save(_delay_figure(plt, doc, doc[key]["delay"]), "delay.png")
    cases = [k for k in ("d", "e") if k in doc]
    if cases:
        save(_isolation_probability_figure(plt, doc, cases), "isolation_probability.png")
        for key in cases:
            save(_isolation_curves_figure(plt, key, doc[key]), f"isolation_curves_{key}.png")
    return written


def _mdf_figure(plt: Any, doc: dict[str, Any], key: str) -> Any:
    """Detection and isolation MDFs per sensor beside their limits, in σ."""
    sig = doc["settings"]["sigma"]
    r = doc[key]
    methods = [m for m in r["mdf"] if m != "limit" and COMP_OFF not in m]
    ids = r["sensor_ids"]
    x = np.arange(len(ids))
    bars = [("limit", r["mdf"]["limit"], "0.6", ""),
            ("isolation limit", r["isolation_mdf"]["limit"], "0.8", "//")]
    colors = ["tab:blue", "tab:orange"]
    for m, c in zip(methods, colors, strict=False):
        bars.append((f"{m}: detection", r["mdf"][m], c, ""))
        bars.append((f"{m}: isolation", r["isolation_mdf"][m], c, "//"))
    w = 0.8 / len(bars)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (label, vals, c, hatch) in enumerate(bars):
        v = [np.nan if y is None else y / sig for y in vals]
        ax.bar(x - 0.4 + (i + 0.5) * w, v, w, label=label, color=c, hatch=hatch,
               edgecolor="k", linewidth=0.5, alpha=0.9 if not hatch else 0.5)
    ax.set_xticks(x, ids)
    ax.set_ylabel("minimum detectable bias step (σ)")
    ax.set_title(f"({key}) {r['title']}", fontsize=10)
    sec = ax.secondary_yaxis("right", functions=(lambda y: y * sig, lambda y: y / sig))
    sec.set_ylabel("rad/s")
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.grid(axis="y", alpha=0.3)
    return fig


def _delay_figure(plt: Any, doc: dict[str, Any], d: dict[str, Any]) -> Any:
    """The detection delay against Lorden's bound."""
    sig = doc["settings"]["sigma"]
    s = np.array(d["sizes_sigma"])
    fig, ax = plt.subplots(figsize=(6, 4))
    mean = [np.nan if v is None else v for v in d["mean_delay_samples"]]
    ax.loglog(s, mean, "o-", label="engine: mean delay")
    ax.loglog(s, [np.nan if v is None else v for v in d["median_delay_samples"]], "x:",
              label="engine: median delay")
    ax.loglog(s, d["lorden_bound_samples"], "k--", label="Lorden: ln(ARL₀)/KL")
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_xlabel(f"bias step on {d['sensor']} (σ = {sig:.3g} rad/s)")
    ax.set_ylabel("detection delay (samples)")
    ax.set_title(f"detection delay at α = {doc['settings']['false_alarm']:g} per epoch",
                 fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _isolation_probability_figure(plt: Any, doc: dict[str, Any], cases: list[str]) -> Any:
    """Correct, wrong and ambiguous isolation against the fault size, GLT and MVT."""
    fig, axes = plt.subplots(1, len(cases), figsize=(6 * len(cases), 4), squeeze=False)
    for ax, key in zip(axes[0], cases, strict=True):
        r = doc[key]
        c = r["isolation_curve"]
        s = np.array(c["sizes_sigma"])
        for m, ls in zip(METHODS, ("--", "-"), strict=True):
            for o, col in (("correct", "tab:green"), ("wrong", "tab:red"),
                           ("ambiguous", "tab:purple")):
                ax.semilogx(s, c[m][o], ls, color=col, marker=".", label=f"{m}: {o}")
        ax.set_xlabel("bias step on " + r["faulty"][0] + " (σ)" + (
            f", {r['faulty'][1]} at {r['magnitudes_sigma'][1] / r['magnitudes_sigma'][0]:g}×"
            if len(r["faulty"]) > 1 else ""))
        ax.set_ylabel("probability within the horizon")
        ax.set_title(f"({key}) isolation of {' and '.join(r['faulty'])} (dashed: "
                     f"{GLT_NAME}, solid: {MVT_NAME})", fontsize=9)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def _isolation_curves_figure(plt: Any, key: str, r: dict[str, Any]) -> Any:
    """MVT's statistics around the fault's onset (the paper's figures 1–4)."""
    cv = r["curves"]
    t = np.array(cv["t"])
    faulty = "+".join(r["faulty"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, blind in zip(axes, (True, False), strict=True):
        for h, y in zip(cv["hypotheses"], cv["statistics"], strict=True):
            if (h == faulty) == blind:
                ax.semilogy(t, np.maximum(y, 1e-3), lw=1, label=f"without {h}")
        ax.axhline(cv["threshold"], color="k", ls="--", lw=1, label="threshold")
        ax.axvline(0.0, color="r", lw=0.8)
        ax.set_xlabel("time after the fault's onset (s)")
        ax.set_title(("tests blind to the faulty sensors (not including the fault)"
                      if blind else "tests including the fault"), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2 if not blind else 1)
    axes[0].set_ylabel("MVT statistic k‖P_S r̄‖²/σ²")
    fig.suptitle(f"({key}) MVT isolation curves, {r['title']} (the paper's figures "
                 f"{'1–2' if key == 'd' else '3–4'})", fontsize=10)
    return fig


def write_outputs(doc: dict[str, Any], out: Path, with_figures: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    (out / "results.md").write_text(markdown(doc))
    written = [out / "results.json", out / "results.md"]
    if with_figures:
        written += figures(doc, out)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--experiments", default=",".join(EXPERIMENTS),
                    help="comma-separated subset of a,b,c,d,e (default all)")
    ap.add_argument("--runs", type=int, default=100,
                    help="Monte Carlo runs per sensor and per case (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="seed of every run (default 0)")
    ap.add_argument("--out", type=Path, required=True, help="folder for results.* and figures")
    ap.add_argument("--rate", type=float, default=200.0, help="sample rate, Hz (default 200)")
    ap.add_argument("--window", type=int, default=50, help="window k (default 50, the engine's)")
    ap.add_argument("--false-alarm", type=float, default=1e-8,
                    help="per-epoch false-alarm probability (default 1e-8, the engine's)")
    ap.add_argument("--detection-probability", type=float, default=0.9,
                    help="detection probability that defines the MDF (default 0.9)")
    ap.add_argument("--horizon", type=float, default=2.0,
                    help="windows after the onset within which a detection counts (default 2)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="worker processes (default: the number of cores)")
    ap.add_argument("--no-figures", action="store_true", help="write results.json/md only")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    args = ap.parse_args(argv)
    exps = [e.strip() for e in args.experiments.split(",") if e.strip()]
    bad = [e for e in exps if e not in EXPERIMENTS]
    if bad or not exps:
        ap.error(f"--experiments: unknown {', '.join(bad) or '(none given)'}; use a,b,c,d,e")
    exps = [e for e in EXPERIMENTS if e in exps]
    if args.runs < 1 or args.jobs < 1 or args.window < 1 or args.horizon <= 0:
        ap.error("--runs, --jobs and --window must be at least 1, --horizon positive")
    if not 0 < args.false_alarm < 0.5 or not 0.5 <= args.detection_probability < 1:
        ap.error("--false-alarm must be in (0, 0.5), --detection-probability in [0.5, 1)")
    if args.rate <= 0 or args.seed < 0:
        ap.error("--rate must be positive, --seed non-negative")
    try:  # before the computation: a long run must not end in a traceback
        check_writable(args.out, "--out", folder=True)
    except ConfigError as exc:
        fail(PROG, str(exc))
    settings = Settings(rate_hz=args.rate, window=args.window, false_alarm=args.false_alarm,
                        detection_probability=args.detection_probability,
                        horizon_windows=args.horizon, runs=args.runs, seed=args.seed)
    t0 = time.perf_counter()
    doc = evaluate(settings, exps, jobs=args.jobs, progress=not args.quiet)
    written = write_outputs(doc, args.out, with_figures=not args.no_figures)
    if not args.quiet:
        print(f"{PROG}: {len(exps)} experiment(s) in {time.perf_counter() - t0:.0f} s on "
              f"{args.jobs} process(es); wrote {', '.join(str(p) for p in written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
