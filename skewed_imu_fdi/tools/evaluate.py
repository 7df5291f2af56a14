"""evaluate: the paper's experiments (a)–(e) by Monte Carlo over the FDI engine, against the
physical limit of a k-sample mean test, (f), sequential detection against Lorden's bound,
and (g), isolation correctness under single, double and sequential faults.

    evaluate [--experiments a,b,c,d,e,f,g] [--runs N] [--seed S] --out DIR
             [--rate HZ] [--window K] [--false-alarm P] [--detection-probability P]
             [--horizon WINDOWS] [--sequential-false-alarm P] [--arl0-cap F]
             [--calibration-runs N] [--calibrated-mdf-runs N]
             [--jobs J | --scheduler ADDRESS]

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

Experiment (c) also runs the comparison of `calibrated` (``c.calibrated`` in results.json):
claim (c) judged with every method's threshold calibrated by Monte Carlo to the same
false-alarm rate under the sensor errors (--calibration-runs healthy runs per method and
condition, as many again to measure the rate; --calibrated-mdf-runs runs per sensor for
the MDF; --calibration-runs 0 leaves it out).

Experiment (f), sequential detection, runs the detectors mvt, glt and glr (SEQUENTIAL_METHODS)
on both arrays without sensor errors, with (a)'s motion and delay measurement, at a
false-alarm probability whose false alarms can be counted (--sequential-false-alarm, default
1e-4; glr's glr_arl0 left at 0, so its threshold follows it). Its measured ARL₀ is the mean
run length (epochs up to and including the first `detected` event) of healthy runs from the
engine's start; a run without one by --arl0-cap / α epochs is censored and counts that length
(the mean can only be too short), and the 90 % interval is the exponential one,
2Σx / χ²_{0.95, 0.05}(2n), on the same lengths. Bias steps of 1–8σ on gyro_1 at 1.25 s then
give the mean delays to the first `detected` event and to the first `isolated` event naming
gyro_1 (runs without them within 40 windows are counted apart, not in the means), beside
Lorden's bound ln(ARL₀)/KL at the detector's measured ARL₀.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..cli.common import check_writable, fail
from ..core.config import ConfigError, first_paragraph
from ..core.engine import FdiConfig, FdiEngine
from ..core.results import DETECTED, ISOLATED
from ..io.threads import one_blas_thread
from ..sim.sensor_model import Motion, SensorErrors, simulate
from . import evaluate_isolation
from .calibrated import calibrated, calibrated_settings
from .evaluate_aggregate import (
    aggregate_case,
    aggregate_delay,
    aggregate_mdf,
    aggregate_sequential,
)
from .evaluate_report import write_outputs
from .evaluate_settings import (
    CASE_FAULT_START,
    CASE_GEOMETRY,
    CASES,
    DELAY_CAP_WINDOWS,
    DELAY_SIZES,
    EXPERIMENTS,
    ISOLATION_METHODS,
    ISOLATION_SIZES,
    MDF_EXPERIMENTS,
    METHODS,
    PAPER_ERRORS,
    SEQUENTIAL_KEYS,
    SEQUENTIAL_METHODS,
    SEQUENTIAL_SENSOR,
    SEQUENTIAL_SIZES,
    Settings,
    settings_json,
)
from .limits import (
    detection_limit,
)
from .montecarlo import (
    T0_NS,
    Run,
    build_geometry,
    critical_size,
    engine_parameters,
    run_pool,
    run_seed,
    scheduler_client,
    stepped_epochs,
    workers,
)

PROG = "evaluate"
# seed streams
_MDF, _DELAY, _ISO, _EXAMPLE, _ARL0, _SEQUENTIAL = 1, 2, 3, 4, 5, 6


# ------------------------------------------------------------------------------- the model
@functools.cache
def _config(settings: Settings, geometry_name: str, errors: bool,
            params: tuple[tuple[str, Any], ...]) -> FdiConfig:
    geom = build_geometry(geometry_name)
    p: dict[str, Any] = {
        **engine_parameters(geom, settings.sigma), "window": settings.window,
        "false_alarm_probability": settings.false_alarm,
    }
    if errors:
        p.update(PAPER_ERRORS)
        p["rate_process_noise"] = settings.rate_process_noise
    p.update(dict(params))
    return FdiConfig.from_parameters(p)


def _readings(settings: Settings, geometry_name: str, errors: bool, duration: float,
              seed: np.random.SeedSequence) -> np.ndarray:
    """A fault-free run of eq. (16): Earth rate plus the paper's random walk g (eq. (18))."""
    geom = build_geometry(geometry_name)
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


def _stamps(settings: Settings, count: int) -> np.ndarray:
    """`_stamp` of epochs 0 .. count − 1 (np.round and round both round half to even)."""
    return T0_NS + np.round(np.arange(count) * 1e9 / settings.rate_hz).astype(np.int64)


class BiasRun(Run):
    """A `Run` of one noise realisation to which bias steps are added from the onset on,
    every size tried from the same engine state at the onset."""

    def __init__(self, settings: Settings, config: FdiConfig, readings: np.ndarray,
                 onset: int, *, dropped_if_false_alarm: bool = False) -> None:
        stamps = _stamps(settings, readings.shape[0])
        # a run its caller drops on a false alarm need not go on to the onset after one:
        # without the filter, nothing else it reports (`calibrating`) depends on the rest
        super().__init__(config, stamps, readings, onset, stop_at_event=dropped_if_false_alarm
                         and not config.compensation_enabled)
        #: the engine raised an alarm before the fault
        self.false_alarm = bool(self.prefix_events)

    def with_fault(self, fault: np.ndarray, epochs: int
                   ) -> Iterable[tuple[int, FdiEngine, Any]]:
        """(epochs since onset, engine, result) with the bias steps `fault` (rad/s per sensor)
        added from the onset on, for at most `epochs` epochs: every epoch the engine
        processes one by one (`Run.stepped`; the quiet ones, processed at once, raise no
        event and change no state or decision, which is all the callers watch)."""
        stop = min(self.onset + epochs, self.readings.shape[0])
        readings = self.readings[self.onset : stop] + fault
        for j, engine, res in self.stepped(readings, self.onset):
            yield j - self.onset, engine, res

    def detected_within(self, fault: np.ndarray, epochs: int) -> int | None:
        """Epochs since onset of the first detection (test rejects), or None."""
        for i, _, res in self.with_fault(fault, epochs):
            if res.decision.detected:
                return i
        return None

    def isolated_within(self, fault: np.ndarray, faulty: tuple[str, ...], epochs: int) -> bool:
        """Whether the first isolation within `epochs` names exactly the faulty sensors."""
        for _, _, res in self.with_fault(fault, epochs):
            for ev in res.events:
                if ev.kind == ISOLATED:
                    return ev.sensors == faulty
        return False

    def delays(self, fault: np.ndarray, faulty: tuple[str, ...], epochs: int
               ) -> tuple[int | None, int | None, bool]:
        """(detection delay, isolation delay, wrong): samples of fault seen up to and
        including the first `detected` event and the first `isolated` event naming exactly
        `faulty` (None: not within `epochs`), and whether an isolation named other sensors
        before it."""
        detected: int | None = None
        wrong = False
        for i, _, res in self.with_fault(fault, epochs):
            for ev in res.events:
                if ev.kind == DETECTED and detected is None:
                    detected = i + 1
                elif ev.kind == ISOLATED:
                    if ev.sensors == faulty:
                        return (i + 1 if detected is None else detected), i + 1, wrong
                    wrong = True
        return detected, None, wrong

    def outcome(self, fault: np.ndarray, faulty: tuple[str, ...], epochs: int
                ) -> tuple[str, tuple[str, ...]]:
        """What the engine made of the fault by the end of the horizon (one of OUTCOMES),
        and the sensors of its first isolation (empty if none)."""
        truth = set(faulty)
        detected = ambiguous = False
        first: tuple[str, ...] = ()
        engine = None
        for _, engine, res in self.with_fault(fault, epochs):
            detected |= res.decision.detected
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


# ------------------------------------------------------------------------------ the tasks
def mdf_task(settings: Settings, key: str, sensor: int, run: int) -> dict[str, Any]:
    """One run of experiment `key` with a fault on `sensor`: every method's critical sizes
    for detection and for correct isolation within the horizon."""
    exp = MDF_EXPERIMENTS[key]
    geom = build_geometry(exp.geometry)
    onset = int(math.ceil(exp.fault_start * settings.rate_hz - 1e-9))
    readings = _readings(settings, exp.geometry, exp.errors,
                         (onset + settings.horizon) / settings.rate_hz,
                         run_seed(settings.seed, key, _MDF, sensor, run))
    limit = float(detection_limit(geom.H, *settings.limit_args)[sensor])
    faulty = (geom.sensor_ids[sensor],)
    unit = np.zeros(geom.n)
    unit[sensor] = 1.0
    out: dict[str, Any] = {}
    for name, params in exp.variants:
        r = BiasRun(settings, _config(settings, exp.geometry, exp.errors, params), readings, onset,
                    dropped_if_false_alarm=True)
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
                         run_seed(settings.seed, "a", _DELAY, 0, run))
    r = BiasRun(settings, _config(settings, CASE_GEOMETRY, False, ()), readings, onset)
    unit = np.zeros(readings.shape[1])
    unit[0] = settings.sigma
    out: list[int | None] = []
    for size in DELAY_SIZES:
        i = r.detected_within(size * unit, cap)
        out.append(None if i is None else i + 1)
    return out


def _case_fault(key: str, size: float, settings: Settings) -> np.ndarray:
    geom = build_geometry(CASE_GEOMETRY)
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
                         run_seed(settings.seed, key, _ISO, 0, run))
    faulty = CASES[key][0]
    out: dict[str, list[tuple[str, tuple[str, ...]]]] = {}
    for name, params in ISOLATION_METHODS.items():
        cfg = _config(settings, CASE_GEOMETRY, False, tuple(sorted(params.items())))
        r = BiasRun(settings, cfg, readings, onset)
        out[name] = [r.outcome(_case_fault(key, s, settings), faulty, settings.horizon)
                     for s in ISOLATION_SIZES[key]]
    return out


def example_task(settings: Settings, key: str) -> dict[str, Any]:
    """Case (d) or (e), one seeded run: what each method isolates, GLT's DFI_j at its
    isolation epoch, and the MVT test statistics over time (the paper's figures 1–4; for
    these the engine is kept from excluding, confirm_epochs huge, so the curves go on)."""
    geom = build_geometry(CASE_GEOMETRY)
    onset = int(math.ceil(CASE_FAULT_START * settings.rate_hz - 1e-9))
    span = 3 * settings.window
    readings = _readings(settings, CASE_GEOMETRY, False, (onset + span) / settings.rate_hz,
                         run_seed(settings.seed, key, _EXAMPLE, 0, 0))
    faulty = CASES[key][0]
    fault = _case_fault(key, CASES[key][1][0], settings)
    out: dict[str, Any] = {"isolated": {}, "isolated_at": {}, "excluded": {}}
    for name, params in ISOLATION_METHODS.items():
        cfg = _config(settings, CASE_GEOMETRY, False, tuple(sorted(params.items())))
        r = BiasRun(settings, cfg, readings, onset)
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
                    window = bool(res.statistics[0] > bank.thresholds[0])
                    out["dfi_test"] = "window" if window else "snapshot"
                    out["dfi"] = [float(x) for x in res.dfi]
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
        res = engine.step_array(_stamp(settings, j),
                                readings[j] + (fault if j >= onset else 0.0))
        if j >= start:
            series.append([float(res.statistics[i]) for i in sel])
    out["curves"] = {
        "t": [(j - onset) / settings.rate_hz for j in range(start, onset + span)],
        "hypotheses": ["+".join(geom.sensor_ids[i] for i in h) for h in names],
        "statistics": np.array(series).T.tolist(),
        "threshold": float(engine.bank.thresholds[sel[0]]),
    }
    return out


def _sequential_config(settings: Settings, geometry_name: str, method: str) -> FdiConfig:
    """(f)'s engine: the method's parameters at the sequential false-alarm probability."""
    params = {**SEQUENTIAL_METHODS[method],
              "false_alarm_probability": settings.sequential_false_alarm}
    return _config(settings, geometry_name, False, tuple(sorted(params.items())))


def arl0_task(settings: Settings, geometry_name: str, run: int
              ) -> dict[str, tuple[int, bool]]:
    """One healthy run of (f) through every method (the same readings): (run length,
    censored) each, the run length the epochs from the engine's start up to and including
    its first `detected` event, or settings.arl0_cap (censored) if none by then."""
    cap = settings.arl0_cap
    item = list(SEQUENTIAL_KEYS).index(geometry_name)
    readings = _readings(settings, geometry_name, False, cap / settings.rate_hz,
                         run_seed(settings.seed, "f", _ARL0, item, run))
    out: dict[str, tuple[int, bool]] = {}
    stamps = _stamps(settings, readings.shape[0])
    for name in SEQUENTIAL_METHODS:
        engine = FdiEngine(_sequential_config(settings, geometry_name, name))
        out[name] = (cap, True)
        for j, res in stepped_epochs(engine, stamps, readings):
            if any(ev.kind == DETECTED for ev in res.events):
                out[name] = (j + 1, False)
                break
    return out


def sequential_task(settings: Settings, geometry_name: str, run: int) -> dict[str, Any]:
    """One run of (f)'s bias steps on SEQUENTIAL_SENSOR through every method, each size from
    the engine's state at the onset (`BiasRun.delays`): the detection and isolation delays
    per size (None: not within the horizon) and whether a healthy sensor was isolated
    first; a run with a false alarm before the onset has none."""
    geom = build_geometry(geometry_name)
    onset = int(math.ceil(CASE_FAULT_START * settings.rate_hz - 1e-9))
    horizon = DELAY_CAP_WINDOWS * settings.window
    item = list(SEQUENTIAL_KEYS).index(geometry_name)
    readings = _readings(settings, geometry_name, False, (onset + horizon) / settings.rate_hz,
                         run_seed(settings.seed, "f", _SEQUENTIAL, item, run))
    faulty = (geom.sensor_ids[SEQUENTIAL_SENSOR],)
    unit = np.zeros(geom.n)
    unit[SEQUENTIAL_SENSOR] = settings.sigma
    out: dict[str, Any] = {}
    for name in SEQUENTIAL_METHODS:
        r = BiasRun(settings, _sequential_config(settings, geometry_name, name), readings,
                    onset, dropped_if_false_alarm=True)
        if r.false_alarm:
            out[name] = {"false_alarm": True}
            continue
        got = [r.delays(size * unit, faulty, horizon) for size in SEQUENTIAL_SIZES]
        out[name] = {"false_alarm": False, "detection": [g[0] for g in got],
                     "isolation": [g[1] for g in got], "wrong": [g[2] for g in got]}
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
    if kind == "arl0":
        return arl0_task(settings, *args)
    if kind == "sequential":
        return sequential_task(settings, *args)
    if kind == "isolation_g":
        return evaluate_isolation.run_cell(settings, *args)
    raise ValueError(kind)


def tasks_for(settings: Settings, experiments: Sequence[str]) -> list[tuple[Any, ...]]:
    """All the work, heaviest first (for an even load over the workers)."""
    tasks: list[tuple[Any, ...]] = []
    if "f" in experiments:
        tasks += [("arl0", g, r) for g in SEQUENTIAL_KEYS for r in range(settings.runs)]
    for key in ("c", "a", "b"):
        if key in experiments:
            n = build_geometry(MDF_EXPERIMENTS[key].geometry).n
            tasks += [("mdf", key, s, r) for r in range(settings.runs) for s in range(n)]
    if "a" in experiments:
        tasks += [("delay", r) for r in range(settings.runs)]
    for key in ("d", "e"):
        if key in experiments:
            tasks += [("isolation", key, r) for r in range(settings.runs)]
            tasks.append(("example", key))
    if "f" in experiments:
        tasks += [("sequential", g, r) for g in SEQUENTIAL_KEYS for r in range(settings.runs)]
    if "g" in experiments:
        tasks += evaluate_isolation.tasks(settings)
    return tasks


def evaluate(settings: Settings, experiments: Sequence[str], jobs: int = 1,
             progress: bool = True, scheduler: Any = None) -> dict[str, Any]:
    """Run the experiments on `jobs` processes, or on the Dask cluster of `scheduler` (an
    address or a ``distributed.Client``: `run_pool`); the results.json document, the same
    either way."""
    tasks = tasks_for(settings, experiments)
    results = run_pool(functools.partial(_run, settings), tasks, jobs, desc=PROG, unit="run",
                       progress=progress, smoothing=0.05, scheduler=scheduler)
    by: dict[tuple[Any, ...], Any] = {tuple(t): r for t, r in zip(tasks, results, strict=True)}
    out: dict[str, Any] = {"settings": settings_json(settings)}
    for key in experiments:
        if key in MDF_EXPERIMENTS:
            n = build_geometry(MDF_EXPERIMENTS[key].geometry).n
            rows = {(s, r): by[("mdf", key, s, r)] for s in range(n) for r in range(settings.runs)}
            out[key] = aggregate_mdf(settings, key, rows)
            if key == "c" and settings.calibration_runs:
                # the claim judged at thresholds calibrated by Monte Carlo
                out[key]["calibrated"] = calibrated(
                    settings, cal_runs=settings.calibration_runs,
                    mdf_runs=settings.calibrated_mdf_runs, jobs=jobs, progress=progress,
                    scheduler=scheduler)
                out[key]["calibrated_settings"] = calibrated_settings(
                    settings.calibration_runs, settings.calibrated_mdf_runs)
            if key == "a":
                out[key]["delay"] = aggregate_delay(
                    settings, [by[("delay", r)] for r in range(settings.runs)])
        elif key == "g":
            out[key] = evaluate_isolation.aggregate(
                settings, {t: r for t, r in by.items() if t[0] == "isolation_g"})
        elif key == "f":
            for g, k in SEQUENTIAL_KEYS.items():
                out[k] = aggregate_sequential(
                    settings, g, [by[("arl0", g, r)] for r in range(settings.runs)],
                    [by[("sequential", g, r)] for r in range(settings.runs)])
        else:
            rows_c = [by[("isolation", key, r)] for r in range(settings.runs)]
            out[key] = aggregate_case(settings, key, rows_c, by[("example", key)])
    return out


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--experiments", default=",".join(EXPERIMENTS),
                    help="comma-separated subset of a,b,c,d,e,f,g (default all)")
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
    ap.add_argument("--sequential-false-alarm", type=float, default=1e-4,
                    help="(f): every detector's per-epoch false-alarm probability (default "
                         "1e-4: its false alarms can be counted)")
    ap.add_argument("--arl0-cap", type=float, default=20.0,
                    help="(f): a healthy run without a detection after this many times "
                         "1/sequential-false-alarm epochs is censored (default 20)")
    ap.add_argument("--calibration-runs", type=int, default=300,
                    help="(c), calibrated: healthy runs that calibrate each method's threshold "
                         "per condition, and as many that validate it (default 300; 0 leaves "
                         "the calibrated comparison out)")
    ap.add_argument("--calibrated-mdf-runs", type=int, default=20,
                    help="(c), calibrated: runs per sensor of each method's MDF (default 20)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="worker processes (default: the number of cores)")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on the Dask distributed cluster of this scheduler (for example "
                    "tcp://10.0.0.5:8786) instead of --jobs local processes; the results are "
                    "the same")
    ap.add_argument("--no-figures", action="store_true", help="write results.json/md only")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    args = ap.parse_args(argv)
    exps = [e.strip() for e in args.experiments.split(",") if e.strip()]
    bad = [e for e in exps if e not in EXPERIMENTS]
    if bad or not exps:
        ap.error(f"--experiments: unknown {', '.join(bad) or '(none given)'}; "
                 "use a,b,c,d,e,f,g")
    exps = [e for e in EXPERIMENTS if e in exps]
    if min(args.runs, args.jobs, args.window, args.calibrated_mdf_runs) < 1 or \
            args.calibration_runs < 0 or args.horizon <= 0:
        ap.error("--runs, --jobs, --window and --calibrated-mdf-runs must be at least 1, "
                 "--calibration-runs 0 or more, --horizon positive")
    if not 0 < args.false_alarm < 0.5 or not 0.5 <= args.detection_probability < 1:
        ap.error("--false-alarm must be in (0, 0.5), --detection-probability in [0.5, 1)")
    if args.rate <= 0 or args.seed < 0:
        ap.error("--rate must be positive, --seed non-negative")
    if not 0 < args.sequential_false_alarm < 0.5 or args.arl0_cap <= 0:
        ap.error("--sequential-false-alarm must be in (0, 0.5), --arl0-cap positive")
    try:  # before the computation: a long run must not end in a traceback
        check_writable(args.out, "--out", folder=True)
    except ConfigError as exc:
        fail(PROG, str(exc))
    settings = Settings(rate_hz=args.rate, window=args.window, false_alarm=args.false_alarm,
                        detection_probability=args.detection_probability,
                        horizon_windows=args.horizon, runs=args.runs, seed=args.seed,
                        sequential_false_alarm=args.sequential_false_alarm,
                        arl0_cap_factor=args.arl0_cap,
                        calibration_runs=args.calibration_runs,
                        calibrated_mdf_runs=args.calibrated_mdf_runs)
    t0 = time.perf_counter()
    with scheduler_client(PROG, args.scheduler) as client:
        where = (f"{args.jobs} process(es)" if client is None else
                 f"the Dask cluster at {args.scheduler} ({workers(client)} workers)")
        doc = evaluate(settings, exps, jobs=args.jobs, progress=not args.quiet,
                       scheduler=client)
    written = write_outputs(doc, args.out, with_figures=not args.no_figures)
    if not args.quiet:
        print(f"{PROG}: {len(exps)} experiment(s) in {time.perf_counter() - t0:.0f} s on "
              f"{where}; wrote {', '.join(str(p) for p in written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
