"""Claim (c) judged with thresholds calibrated by Monte Carlo (issue 16): the paper's methods
and the optimal robust design's two ways of using its robustness, each at the same measured
false-alarm rate under the sensor errors, then the MDF per sensor.

A χ² test with a threshold from the noise alone says nothing about a design's robustness
when sensor errors are present: every method either false-alarms or is widened until it
does not. Here every method gets the threshold that gives it the same per-epoch false-alarm
rate (`TARGET_FALSE_ALARM`) under the errors, measured on healthy runs, and only then are
their minimum detectable faults compared. The methods (`CALIBRATED_METHODS`):

* ``potter+glt``: Potter's parity, GLT;
* ``optimal_robust+mvt``: the optimal robust design (eqs. 6-7) with every direction, MVT;
* ``optimal_robust+mvt, most robust``: its n − 4 most robust directions (parity_dimensions);
* ``optimal_robust+mvt, per-direction widening``: every direction, each widened by its own
  error variance (parity_widening per_direction).

The robust designs are designed for the motion's RMS rates (design_rate_stddev).

Conditions: the dodecahedron and the cone; the paper's sensor errors and ten times its
misalignment; compensation off, and compensation on with the fault while the filter is
still calibrating (its start-up: the errors it has not yet learnt widen the tests). The
array turns (`MOTION`, a ground robot: mostly yaw), since on a static array the rate-borne
errors vanish and only the biases are left, the same for every direction.

Per condition and method:

1. calibration: `cal_runs` healthy runs, the engine run without decisions up to the onset
   and through the horizon; per epoch of the horizon the smallest threshold scale at which
   its detection test stays quiet (the window's and this epoch's own statistic over their
   threshold; while calibrating, this epoch's alone, as the engine decides). The threshold
   scale is the (1 − target) quantile of them over all epochs;
2. validation: as many other healthy runs: the false-alarm rate is the share of their
   horizon epochs whose test rejects at that scale (the test's own exceedances; without
   compensation the errors stay fixed through a run and its alarms come in runs of epochs,
   so calibration and validation there take `OFF_RUNS_FACTOR` times more runs);
3. MDF: the smallest bias step on each sensor detected within the horizon in
   `detection_probability` of `mdf_runs` runs, by bisection per run with common random
   numbers (as evaluate's MDF).

The fault, and so the horizon, starts at `ONSET_S` after the start.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..cli.common import check_writable, fail
from ..core.config import ConfigError
from ..core.engine import FdiConfig, FdiEngine
from ..io.threads import one_blas_thread
from ..sim.sensor_model import Motion, SensorErrors, simulate
from .evaluate_settings import PAPER_ERRORS, Settings
from .montecarlo import (
    BRACKET_LIMIT,
    Run,
    build_geometry,
    critical_size,
    engine_parameters,
    finite_or_none,
    quantile_size,
    run_pool,
    scheduler_client,
    seed_sequence,
    stamps_of,
)

#: the per-epoch false-alarm rate every method is calibrated to: one the runs measure. Under
#: sensor errors false alarms come in whole runs (a run's errors hold for its horizon; while
#: calibrating, about 1 % of runs on the cone is one whose filter has not learnt them by the
#: onset, alarming at every epoch), so a rate is measured by the runs that reach it: at 1e-3
#: two to five of 1800, which measures it to a factor of 2-4; at 1e-2 dozens
TARGET_FALSE_ALARM = 1e-2
#: without compensation, calibration and validation take this many times more runs
OFF_RUNS_FACTOR = 3
#: a ground robot turning: mostly yaw (rad/s, Hz)
MOTION_AMPLITUDE = (0.05, 0.05, 0.5)
MOTION_FREQUENCY = (0.3, 0.5, 0.7)
ONSET_S = 1.0  # the fault's start: the compensation filter is still calibrating then
GEOMETRIES = ("dodecahedron6", "cone5")
#: a threshold scale that no statistic reaches: the start-up runs without decisions
QUIET_SCALE = 1e300
CALIBRATED_METHODS: dict[str, dict[str, Any]] = {
    "potter+glt": {"parity_design": "potter", "detector": "glt",
                   "parity_widening": "max_eigenvalue"},
    "optimal_robust+mvt": {"parity_design": "optimal_robust", "detector": "mvt",
                           "parity_widening": "max_eigenvalue"},
    "optimal_robust+mvt, most robust": {"parity_design": "optimal_robust", "detector": "mvt",
                                        "parity_widening": "max_eigenvalue",
                                        "parity_dimensions": -1},  # n − 4
    "optimal_robust+mvt, per-direction widening": {
        "parity_design": "optimal_robust", "detector": "mvt",
        "parity_widening": "per_direction"},
}
_CAL, _VAL, _MDF = 11, 12, 13  # seed streams
#: the condition of the paper's (c), whose figures stand at the top of each method's entry
PRIMARY = "dodecahedron6, paper errors, compensation calibrating"


def error_levels() -> dict[str, dict[str, float]]:
    """The sensor errors of the conditions: the paper's, and ten times its misalignment."""
    return {"paper errors": dict(PAPER_ERRORS),
            "10x misalignment": {**PAPER_ERRORS,
                                 "misalignment_stddev": 10 * PAPER_ERRORS["misalignment_stddev"]}}


@dataclasses.dataclass(frozen=True)
class Condition:
    """One geometry, one error level, compensation off or on (still calibrating)."""

    geometry: str
    errors: str
    compensation: str  # 'off' or 'calibrating'

    @property
    def key(self) -> str:
        return f"{self.geometry}, {self.errors}, compensation {self.compensation}"


def conditions() -> list[Condition]:
    return [Condition(g, e, c) for g in GEOMETRIES for e in error_levels()
            for c in ("off", "calibrating")]


def method_parameters(method: str, cond: Condition) -> dict[str, Any]:
    """The engine parameters of a method under a condition."""
    p = dict(CALIBRATED_METHODS[method])
    n = build_geometry(cond.geometry).n
    if p.get("parity_dimensions") == -1:
        p["parity_dimensions"] = n - 4
    if p["parity_design"] == "optimal_robust":
        p["design_rate_stddev"] = [a / math.sqrt(2.0) for a in MOTION_AMPLITUDE]
    return p


@functools.cache
def _config(settings: Settings, cond: Condition, method: str) -> FdiConfig:
    geom = build_geometry(cond.geometry)
    p: dict[str, Any] = {**engine_parameters(geom, settings.sigma), "window": settings.window,
                         "false_alarm_probability": settings.false_alarm,
                         **error_levels()[cond.errors],
                         "compensation": "off" if cond.compensation == "off" else "on",
                         **method_parameters(method, cond)}
    return FdiConfig.from_parameters(p).replaced(threshold_scale=QUIET_SCALE)


def _readings(settings: Settings, cond: Condition, seed: np.random.SeedSequence) -> np.ndarray:
    geom = build_geometry(cond.geometry)
    s_err, s_noise = seed.spawn(2)
    err = SensorErrors.draw(geom.n, np.random.default_rng(s_err), **error_levels()[cond.errors])
    duration = (_onset(settings) + settings.horizon) / settings.rate_hz
    motion = Motion("sinusoid", amplitude=MOTION_AMPLITUDE, frequency=MOTION_FREQUENCY)
    return simulate(geom, rate_hz=settings.rate_hz, duration=duration,
                    noise_stddev=settings.sigma, errors=err, motion=motion,
                    rng=np.random.default_rng(s_noise)).readings


def _onset(settings: Settings) -> int:
    return int(math.ceil(ONSET_S * settings.rate_hz - 1e-9))


def _stamps(settings: Settings, count: int) -> np.ndarray:
    return stamps_of(np.arange(count) / settings.rate_hz)


def _run(settings: Settings, cond: Condition, method: str, stream: int, item: int, run: int,
         scale: float) -> tuple[Run, np.ndarray]:
    """A healthy run through the engine without decisions up to the onset, the engine then
    set to test at `scale` (its snapshot kept for every fault tried)."""
    readings = _readings(settings, cond,
                         seed_sequence(settings.seed, cond.key, stream, item, run))
    onset = _onset(settings)
    r = Run(_config(settings, cond, method), _stamps(settings, readings.shape[0]), readings,
            onset)
    r.change_engine(lambda engine: engine.set_threshold_scale(scale))
    return r, readings


def ratio_task(settings: Settings, cond: Condition, method: str, run: int,
               stream: int = _CAL) -> list[float]:
    """Per horizon epoch of a healthy run (of the calibration's; `stream` _VAL: of the
    validation's), the smallest threshold scale at which the detection test stays quiet:
    the test's own exceedances, whatever the engine would do after the first."""
    r, readings = _run(settings, cond, method, stream, 0, run, QUIET_SCALE)
    engine = r.engine()
    onset = r.onset
    out: list[float] = []
    for j in range(onset, readings.shape[0]):
        base = float(engine.bank.base_thresholds[0])
        res = engine.step_array(int(r.stamps[j]), readings[j])
        T1 = res.snapshot_statistics
        T = res.statistics
        value = float(T1[0]) if T1 is not None and T1.size else 0.0
        if not engine.calibrating and T is not None and T.size:
            value = max(value, float(T[0]))
        out.append(value / base)
    return out


def false_alarm_task(settings: Settings, cond: Condition, method: str, run: int,
                     scale: float, stream: int = _VAL) -> tuple[int, int]:
    """(epochs whose test rejects, epochs) over the horizon of a healthy run (of the
    validation runs; `stream` _CAL: of the calibration's), the engine deciding at `scale`:
    what the engine does, its reaction to a false alarm (an isolation, a smaller bank)
    included."""
    r, readings = _run(settings, cond, method, stream, 0, run, scale)
    alarms = epochs = 0
    engine = r.engine()
    for j in range(r.onset, readings.shape[0]):
        alarms += bool(engine.step_array(int(r.stamps[j]), readings[j]).decision.detected)
        epochs += 1
    return alarms, epochs


def error_scale(settings: Settings, cond: Condition, sensor: int) -> float:
    """A size of the order of the sensor's MDF under the errors, the bisection's first
    bracket: the physical limit; without compensation widened by the error priors at the
    motion's RMS rate."""
    from .limits import detection_limit
    geom = build_geometry(cond.geometry)
    limit = float(detection_limit(geom.H, *settings.limit_args)[sensor])
    if cond.compensation != "off":
        return limit
    e = error_levels()[cond.errors]
    w = np.asarray(MOTION_AMPLITUDE) / math.sqrt(2.0)
    var = (e["misalignment_stddev"] ** 2 + e["scale_factor_stddev"] ** 2) * float(w @ w) + \
        e["bias_stddev"] ** 2
    return limit * math.sqrt(1.0 + settings.window * var / settings.sigma**2)


def mdf_task(settings: Settings, cond: Condition, method: str, sensor: int, run: int,
             scale: float) -> float:
    """The critical size of a bias step on `sensor` in one run (inf: not detected; NaN: the
    run alarms without the fault, a false alarm in its horizon, and is left out of the
    MDF: at the calibrated rate some runs do, and each would count as a detection of any
    size)."""
    r, readings = _run(settings, cond, method, _MDF, sensor, run, scale)
    n = readings.shape[1]
    unit = np.zeros(n)
    unit[sensor] = 1.0
    onset, stop = r.onset, readings.shape[0]

    def detects(b: float) -> bool:
        for _, _, res in r.stepped(readings[onset:stop] + b * unit, onset):
            if res.decision.detected:
                return True
        return False

    if detects(0.0):
        return math.nan
    scale = error_scale(settings, cond, sensor)
    size = critical_size(detects, scale)
    if math.isinf(size) and cond.compensation != "off":  # more than the filter's start-up
        size = critical_size(detects, scale * BRACKET_LIMIT)
    return size


def _task(settings: Settings, task: tuple[Any, ...]) -> Any:
    kind, *args = task
    if kind == "ratio":
        return ratio_task(settings, *args)
    if kind == "validate":
        return ratio_task(settings, *args, stream=_VAL)
    return mdf_task(settings, *args)


def runs_for(cond: Condition, cal_runs: int) -> int:
    """Healthy runs that calibrate (and as many that validate) a method under `cond`:
    without compensation the errors stay fixed through a run, so its false alarms come in
    runs of epochs, and measuring the same rate takes OFF_RUNS_FACTOR times more runs."""
    return cal_runs * (OFF_RUNS_FACTOR if cond.compensation == "off" else 1)


def refused(settings: Settings, cond: Condition, method: str) -> str | None:
    """Why the engine refuses `method` under `cond` (its ConfigError), or None: the most
    robust directions of the cone, whose two are equally robust at any rate."""
    try:
        _config(settings, cond, method)
    except ConfigError as exc:
        return str(exc)
    return None


def calibrated(settings: Settings, *, cal_runs: int, mdf_runs: int, jobs: int = 1,
               progress: bool = True, scheduler: Any = None,
               conds: Sequence[Condition] | None = None,
               methods: Sequence[str] | None = None,
               recorded: dict[str, Any] | None = None) -> dict[str, Any]:
    """Results.json's ``c.calibrated``: per condition, per method, the threshold scale and
    threshold, the measured false-alarm rate and the MDF per sensor (rad/s); where the
    engine refuses the method, why (``refused``) instead. With `recorded` (an earlier
    ``c.calibrated``), its calibration (scales and rates) is kept and only the MDFs are
    measured again."""
    conds = list(conds or conditions())
    methods = list(methods or CALIBRATED_METHODS)
    why = {(c, m): refused(settings, c, m) for c in conds for m in methods}
    pairs = [(c, m) for c in conds for m in methods if why[c, m] is None]
    pool = functools.partial(run_pool, jobs=jobs, progress=progress, scheduler=scheduler,
                             unit="run")
    if recorded is not None:
        scales = {(c, m): float(recorded[m]["conditions"][c.key]["threshold_scale"])
                  for c, m in pairs}
        rates = {(c, m): float(recorded[m]["conditions"][c.key]["false_alarm_rate"])
                 for c, m in pairs}
    else:
        scales, rates = _calibrate(settings, pairs, cal_runs, pool)
    # 2. MDF
    tasks = [("mdf", c, m, s, r, scales[c, m]) for c, m in pairs
             for s in range(build_geometry(c.geometry).n) for r in range(mdf_runs)]
    results = pool(functools.partial(_task, settings), tasks, desc="mdf")
    out: dict[str, Any] = {m: {"conditions": {}} for m in methods}
    for c in conds:
        geom = build_geometry(c.geometry)
        for m in methods:
            if why[c, m] is not None:
                out[m]["conditions"][c.key] = {"refused": why[c, m],
                                               "parameters": method_parameters(m, c)}
                continue
            mdf, alarmed = [], []
            for s in range(geom.n):
                sizes = [res for t, res in zip(tasks, results, strict=True)
                         if t[0] == "mdf" and t[1] == c and t[2] == m and t[3] == s]
                quiet = [x for x in sizes if not math.isnan(x)]
                alarmed.append(len(sizes) - len(quiet))
                mdf.append(finite_or_none(quantile_size(quiet, settings.detection_probability)))
            cfg = _config(settings, c, m)
            base = FdiEngine(cfg.replaced(threshold_scale=1.0)).bank.thresholds[0]
            out[m]["conditions"][c.key] = {
                "mdf": mdf, "mdf_runs_left_out": alarmed, "false_alarm_rate": rates[c, m],
                "runs": runs_for(c, cal_runs),
                "threshold": float(base * scales[c, m]), "threshold_scale": scales[c, m],
                "parameters": method_parameters(m, c)}
    primary = PRIMARY if PRIMARY in {c.key for c in conds} else conds[0].key
    for m in methods:  # the paper's (c): the dodecahedron with its errors, compensating
        top = out[m]["conditions"][primary]
        out[m].update({k: top.get(k) for k in ("mdf", "false_alarm_rate", "threshold")})
        out[m]["condition"] = primary
    return out


def _calibrate(settings: Settings, pairs: list[tuple[Condition, str]], cal_runs: int,
               pool: Any) -> tuple[dict[tuple[Condition, str], float],
                                   dict[tuple[Condition, str], float]]:
    """Per (condition, method): the threshold scale from the calibration runs' ratios, and
    the false-alarm rate it gives on the validation runs."""
    tasks = [(kind, c, m, r) for kind in ("ratio", "validate") for c, m in pairs
             for r in range(runs_for(c, cal_runs))]
    ratios = pool(functools.partial(_task, settings), tasks, desc="calibrate")

    def pooled(kind: str, c: Condition, m: str) -> np.ndarray:
        return np.concatenate([np.asarray(ratios[i], dtype=float) for i, t in enumerate(tasks)
                               if t[0] == kind and t[1] == c and t[2] == m])
    scales: dict[tuple[Condition, str], float] = {}
    rates: dict[tuple[Condition, str], float] = {}
    for c, m in pairs:
        scales[c, m] = float(np.quantile(pooled("ratio", c, m), 1.0 - TARGET_FALSE_ALARM,
                                         method="higher"))
        rates[c, m] = float(np.mean(pooled("validate", c, m) > scales[c, m]))
    return scales, rates


def calibrated_settings(cal_runs: int, mdf_runs: int) -> dict[str, Any]:
    """What results.json's ``c.calibrated_settings`` says of the calibrated comparison."""
    return {"target_false_alarm_rate": TARGET_FALSE_ALARM, "calibration_runs": cal_runs,
            "validation_runs": cal_runs, "mdf_runs": mdf_runs,
            "motion": {"kind": "sinusoid", "amplitude": list(MOTION_AMPLITUDE),
                       "frequency": list(MOTION_FREQUENCY)},
            "onset_s": ONSET_S, "primary_condition": PRIMARY,
            "off_runs_factor": OFF_RUNS_FACTOR,
            "false_alarm_rate": "share of the horizon epochs of healthy validation runs "
                                "(as many as calibrate; compensation off: off_runs_factor "
                                "times more) whose detection test rejects at the calibrated "
                                "threshold",
            "threshold": "the window detection test's threshold (the statistic's units) "
                         "after calibration: threshold_scale times its chi-square value"}


PROG = "calibrated"


def startup_task(settings: Settings, cond: Condition, method: str, run: int
                 ) -> tuple[bool, bool]:
    """A healthy run of the calibration's (`_CAL`) through the engine deciding from its
    first epoch at its own thresholds (threshold_scale 1): (whether it alarmed, whether it
    excluded a gyro, every one healthy)."""
    readings = _readings(settings, cond, seed_sequence(settings.seed, cond.key, _CAL, 0, run))
    engine = FdiEngine(_config(settings, cond, method).replaced(threshold_scale=1.0))
    for j, stamp in enumerate(_stamps(settings, readings.shape[0])):
        engine.step_array(int(stamp), readings[j])
    return (any(e.kind == "detected" for e in engine.events),
            any(e.kind == "isolated" for e in engine.events))


def startup_alarms(settings: Settings, runs: int, method: str = "optimal_robust+mvt",
                   jobs: int = 1, progress: bool = False) -> list[dict[str, Any]]:
    """Per compensating condition: of `runs` healthy runs (the array turning from the first
    epoch), how many the engine alarms on, and how many it excludes a healthy gyro in, at
    its own thresholds: the start-up's consistency (README, 'Compensation')."""
    conds = [c for c in conditions() if c.compensation != "off"]
    tasks = [(c, r) for c in conds for r in range(runs)]
    res = run_pool(functools.partial(_startup, settings, method), tasks, jobs=jobs,
                   progress=progress, unit="run", desc="start-up")
    out = []
    for c in conds:
        got = [x for (cc, _), x in zip(tasks, res, strict=True) if cc == c]
        out.append({"condition": c.key, "method": method, "runs": runs,
                    "alarmed": sum(a for a, _ in got), "excluded": sum(b for _, b in got)})
    return out


def _startup(settings: Settings, method: str, task: tuple[Condition, int]) -> tuple[bool, bool]:
    return startup_task(settings, task[0], method, task[1])


def main(argv: list[str] | None = None) -> int:
    """Claim (c) at calibrated thresholds again, into an evaluate output that has it.

        python -m skewed_imu_fdi.tools.calibrated [--out DIR] [--calibration-runs N]
            [--calibrated-mdf-runs N] [--jobs J | --scheduler ADDRESS] [--quiet]

    Recomputes ``c.calibrated`` of DIR/results.json (default docs/evaluation) with the
    evaluate settings recorded there, keeps its other experiments, and writes results.json
    and results.md again: more runs, or a cluster, for the comparison alone.
    """
    one_blas_thread()
    from .evaluate_report import write_outputs  # (it imports nothing of this module)

    ap = argparse.ArgumentParser(prog=PROG, description=(main.__doc__ or "").split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/evaluation"),
                    help="the evaluate output folder (default docs/evaluation)")
    ap.add_argument("--calibration-runs", type=int, default=None,
                    help="healthy runs per method and condition (default: the recorded "
                         "number)")
    ap.add_argument("--calibrated-mdf-runs", type=int, default=None,
                    help="runs per sensor of each MDF (default: the recorded number)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on the Dask distributed cluster of this scheduler")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    ap.add_argument("--mdf-only", action="store_true",
                    help="keep the recorded calibration (thresholds, false-alarm rates) and "
                         "measure the MDFs again")
    ap.add_argument("--startup-alarms", type=int, default=0, metavar="RUNS",
                    help="instead: print how many of RUNS healthy runs per compensating "
                         "condition the engine alarms on at its own thresholds (its "
                         "start-up's consistency), and write nothing")
    args = ap.parse_args(argv)
    if args.startup_alarms:
        for row in startup_alarms(Settings(), args.startup_alarms, jobs=args.jobs,
                                  progress=not args.quiet):
            print(f"{row['condition']}: {row['alarmed']} of {row['runs']} healthy runs "
                  f"alarmed, {row['excluded']} excluded a healthy gyro ({row['method']})")
        return 0
    path = args.out / "results.json"
    try:
        doc = json.loads(path.read_text())
        check_writable(args.out, "--out", folder=True)
    except (OSError, ValueError, ConfigError) as exc:
        fail(PROG, f"{path}: cannot be read and written again ({exc})")
    if not isinstance(doc, dict) or "settings" not in doc or "c" not in doc:
        fail(PROG, f"{path}: not an evaluate output with experiment (c)")
    recorded = doc["settings"]
    names = {f.name for f in dataclasses.fields(Settings)}
    settings = Settings(**{k: v for k, v in recorded.items() if k in names})
    cal_runs = settings.calibration_runs if args.calibration_runs is None \
        else args.calibration_runs
    mdf_runs = settings.calibrated_mdf_runs if args.calibrated_mdf_runs is None \
        else args.calibrated_mdf_runs
    if min(cal_runs, mdf_runs, args.jobs) < 1:
        ap.error("--calibration-runs, --calibrated-mdf-runs and --jobs must be at least 1")
    settings = dataclasses.replace(settings, calibration_runs=cal_runs,
                                   calibrated_mdf_runs=mdf_runs)
    with scheduler_client(PROG, args.scheduler) as client:
        doc["c"]["calibrated"] = calibrated(
            settings, cal_runs=cal_runs, mdf_runs=mdf_runs, jobs=args.jobs,
            progress=not args.quiet, scheduler=client,
            recorded=doc["c"].get("calibrated") if args.mdf_only else None)
    doc["c"]["calibrated_settings"] = calibrated_settings(cal_runs, mdf_runs)
    doc["settings"].update(calibration_runs=cal_runs, calibrated_mdf_runs=mdf_runs)
    written = write_outputs(doc, args.out, with_figures=False)
    if not args.quiet:
        print(f"{PROG}: wrote {', '.join(str(p) for p in written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
