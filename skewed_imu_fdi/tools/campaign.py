"""campaign: every fault the field knows, on every sensor, from the MDF to large (issue 6).

    python -m skewed_imu_fdi.tools.campaign [--quick] [--jobs J | --scheduler ADDRESS]
        [--detector mvt|glt|glr] [--json FILE] [--no-progress]

Runs `FdiEngine` (the engine `fdi_node` and `replay` call) over seeded simulations and
prints a pass table (markdown, one row per fault type x geometry x condition) and a
summary line. Exit status 0 when every case and every sequence passes, 1 otherwise.

Geometries: the dodecahedron (6), the cone (5) and a seven-sensor random skewed array (the
first draw of ``SeedSequence([7, 7, 0])``, unit normal vectors). Every fault goes on every
sensor of each.

Conditions (200 Hz, engine defaults: window k = 50, false-alarm probability 1e-8):

* ``errors``: tactical-grade gyros, noise 1e-5 rad/s, misalignment 3.1416e-3 rad, scale
  factor 1e-3, bias 3e-5 rad/s (drawn per case), maneuver (2, 1, 0.5) rad/s at
  (0.3, 0.5, 0.7) Hz; compensation on. The filter calibrates in 2-6 s: faults start at 8 s.
* ``clean``: the paper's noise 6.871368e-08 rad/s, no sensor errors, a smaller maneuver
  (0.5, 0.3, 0.2) rad/s at (0.4, 0.3, 0.2) Hz; faults start at 2 s.
* ``static``: the same gyros on a static array (Earth rate only, the paper's setting).

Every run lasts 4 s after the fault starts.

Sizes. The physical limit for a bias on sensor j,
b_min,j = (z_{a/2} + z_b) sigma / sqrt(k (1 - A_jj)), with the engine's k = 50, a = 1e-8 / 2
(the engine gives half of its false-alarm probability to the window test and half to the
snapshot test) and detection probability 1 - b = 0.9; the k = 1 limit b1_j is the same for
a single epoch (the snapshot test). Multiples 1, 1.5, 3, 10, 100 and 1000 of:

* bias: b_min,j (rad/s);
* ramp: b_min,j per second (rad/s^2): the drift crosses the multiple of the MDF 1 s after
  it starts;
* scale: b_min,j / rms(h_j . w) over the faulty part of the run (dimensionless): the
  reading error delta_s h_j . w then has the multiple of the MDF as its rms (on the static
  array the Earth rate makes it exactly a bias of that size);
* noise: b1_j (extra white noise of that std: one faulty epoch is typically the size the
  snapshot test catches);
* intermittent: spikes of b1_j on 10 % of the epochs.

Isolation has a limit of its own: every test but the faulty sensor's must reject (with six
or more gyros the pairs' too), and the hardest, 'without S', sees only the share
s_j = min_S (1 - A^(-S)_jj) of the fault, so b_iso,j = (z_{a/2} + z_b) sigma / sqrt(k s_j):
1.90 x b_min on the dodecahedron (a pair nearly explains a single fault: sin 0.53), 1.70 x on
the cone (s_j = 0.138: the two neighbours of a cone sensor nearly explain its fault), 1.65 to
3.37 x on random7.

A configuration that tests fewer parity directions (``--set parity_dimensions=m``) is
judged by the limits of the directions it keeps (`limits.design_limits`): the shares are
what the m rows see of a fault, |V_m e_j|^2, and what the hardest 'without i' test within
them sees; a fault the kept directions cannot isolate (two sensors with one direction
between them: isolation share 0, limit inf) must be detected, never isolated wrongly, and
is left out of the sequences' parity steps (where no sensor of the remaining set can be
isolated at all, the step's sensor reads NaN instead). With every direction (the default)
these are the limits above, to the bit.

Double faults (arrays of six or more, whose redundancy mode isolates pairs): bias steps of
1.5, 3 and 10 x b_min,j on sensor j and, at the same time, on the next sensor in cyclic
order with 0.8 (``double``) or -0.6 (``double_opposed``) of that size. Detected at every
size; never a healthy sensor excluded; isolating both is not required (for some ratios
another pair explains the same parity vector, and the FDI then says 'ambiguous').

Sizeless faults: stuck-at (output frozen at its last healthy value), NaN readings, +inf
readings, the sensor missing from the message. Stuck-at on the static array is left out: a
constant input frozen is the input plus one frozen noise sample, a bias of about 1 sigma
below the MDF and no change of the mean at all; nothing in the readings tells it apart.

Disturbances that must not exclude anything: ``dropout`` (NaN for 50 ms, half of
missing_timeout), ``glitch`` (a burst of glitch_samples = 3 epochs of 10 and 1000 b1_j) and
``late`` (2 % of the messages delivered 1 to 400 epochs late, plus one duplicate: their
stamps go back, the engine rejects them; nothing else may change).

Sequences: on every geometry and condition, starting from each sensor in turn, bias faults
of 3 x the isolation limit of the remaining set, one after the other, isolated by parity
down to four sensors (the next sensor in cyclic order that the remaining set can isolate at
all, s_j >= 0.05: random7 without gyro_5 and gyro_6 cannot tell gyro_2 from gyro_7, whose
parity columns are 0.9996 parallel, so such a sensor is passed over and recorded), then one
sensor reads NaN (4 -> 3) and one goes missing from the message (3 -> 2):
both excluded after missing_timeout. Checked: each exclusion names the right sensor in its
time bound, the redundancy mode after each, the rate with three gyros (normalised error
squared against the reported covariance) and no rate with fewer than three.

A case passes when nothing is wrongly isolated, nothing is detected before the fault, every
fault at or above 1.5 x its MDF (and every sizeless one) is detected, and every fault at or
above 1.5 x its isolation limit (and every sizeless one) has its sensor isolated (all three
geometries isolate single faults: n >= 5). Rate NEES: mean of
e' P^-1 e over the epochs after the faulty sensor's exclusion (e = rate - truth, P the
reported covariance; about 3 when the covariance is right).

Field conditions (tools/field.py): still starts of 3 and 10 s, a minute of turning about one
axis before the others, the two real IMU recordings' motion, and 30 minutes of drifting
biases, on every geometry at the paper's and ten times the paper's misalignment: each a
healthy run that must raise nothing and the same run with a 20 sigma bias step (isolated
within 1 s) and a 5 sigma/s ramp (within 6 s). --quick runs the 30-minute drift on the
dodecahedron alone and one seed; the full campaign runs FIELD_SEEDS seeds.

Seeds: each case's sensor errors and noise come from ``SeedSequence`` of its parameters
(geometry, condition, sensor); the sizes and kinds of one sensor share that realisation
(common random numbers), so the engine runs to the fault start once per sensor and each
case continues from a copy of it. Cases run in parallel over --jobs processes.
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..cli.common import ConfigError, check_writable, fail
from ..core.config import first_paragraph, plain_text
from ..core.engine import FdiConfig
from ..core.geometry import Geometry
from ..core.results import ISOLATED, StepResult
from ..sim.sensor_model import Fault, Motion, SensorErrors, Simulation, simulate
from . import field as field_conditions
from .limits import POWER, design_limits, design_shares, detection_limit
from .montecarlo import (
    GEOMETRIES,
    PAPER_NOISE,
    SEED,
    T0_NS,
    Payload,
    Run,
    build_geometry,
    engine_parameters,
    engine_settings,
    run_pool,
    scheduler_client,
    seed_sequence,
    stamps_of,
    step_stream,
)

PROG = "campaign"
RATE_HZ = 200.0
ERRORS = {"noise_stddev": 1e-5, "misalignment_stddev": 3.1416e-3, "scale_factor_stddev": 1e-3,
          "bias_stddev": 3e-5}
MULTIPLES = (1.0, 1.5, 3.0, 10.0, 100.0, 1000.0)
GLITCH_MULTIPLES = (10.0, 1000.0)
DOUBLE_MULTIPLES = (1.5, 3.0, 10.0)
#: faults at or above this multiple of their MDF must be detected and isolated
MUST_DETECT = 1.5
AFTER = 4.0  # s of run after the fault start
DROPOUT_S = 0.05
LATE_SHARE = 0.02
SEQUENCE_SPACING = 2.5  # s between the faults of a sequence
SEQUENCE_MULTIPLE = 3.0
PARITY_BOUND = 1.0  # s: a bias of 3 x the isolation limit is isolated within this
MIN_SHARE = 0.05  # a sequence's next parity fault goes on a sensor the rest can isolate
SCHEMA_VERSION = 2
FIELD_SEEDS = (0, 1)  # realisations of every field case in the full campaign


# ------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class Condition:
    """Sensor grade, errors and motion of one column of the campaign."""

    name: str
    noise: float
    errors: bool
    motion: Motion
    fault_start: float

    def describe(self) -> str:
        m = self.motion
        motion = "static" if m.kind == "static" else \
            f"sinusoid {tuple(m.amplitude)} rad/s at {tuple(m.frequency)} Hz"
        errs = ", ".join(f"{k} {v:g}" for k, v in ERRORS.items() if k != "noise_stddev")
        return (f"noise {self.noise:g} rad/s, " + (f"{errs}, compensation on, " if self.errors
                                                   else "no sensor errors, ")
                + f"{motion}, faults at {self.fault_start:g} s")


CONDITIONS: dict[str, Condition] = {
    "errors": Condition("errors", ERRORS["noise_stddev"], True,
                        Motion("sinusoid", amplitude=(2.0, 1.0, 0.5),
                               frequency=(0.3, 0.5, 0.7), phase=(0.0, 1.0, 2.0)), 8.0),
    "clean": Condition("clean", PAPER_NOISE, False,
                       Motion("sinusoid", amplitude=(0.5, 0.3, 0.2),
                              frequency=(0.4, 0.3, 0.2)), 2.0),
    "static": Condition("static", PAPER_NOISE, False, Motion("static"), 2.0),
}


@dataclass(frozen=True)
class Kind:
    """A fault type: how its size is given and what the engine must do about it."""

    name: str
    multiples: tuple[float, ...] | None  # None: sizeless
    expect: str  # 'isolate' or 'ignore' (nothing may be excluded)
    unit: str = ""
    may_detect: bool = False  # for 'ignore' kinds: a detection is fine (a glitch is seen)


KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("bias", MULTIPLES, "isolate", "rad/s"),
    Kind("ramp", MULTIPLES, "isolate", "rad/s^2"),
    Kind("stuck", None, "isolate"),
    Kind("noise", MULTIPLES, "isolate", "rad/s"),
    Kind("scale", MULTIPLES, "isolate", "1"),
    Kind("intermittent", MULTIPLES, "isolate", "rad/s"),
    Kind("nan", None, "isolate"),
    Kind("inf", None, "isolate"),
    Kind("missing", None, "isolate"),
    Kind("dropout", None, "ignore"),
    Kind("glitch", GLITCH_MULTIPLES, "ignore", "rad/s", may_detect=True),
    Kind("late", None, "ignore"),
    Kind("double", DOUBLE_MULTIPLES, "pair", "rad/s"),
    Kind("double_opposed", DOUBLE_MULTIPLES, "pair", "rad/s"),
)}
#: the partner's size over the first sensor's, per double kind
DOUBLE_RATIOS = {"double": 0.8, "double_opposed": -0.6}


def applicable(kind: str, condition: str, n: int = 6) -> bool:
    """Stuck-at on a static array is physically invisible (see the module docstring);
    double faults only where the redundancy mode isolates pairs (n >= 6)."""
    if kind in DOUBLE_RATIOS:
        return n >= 6
    return not (kind == "stuck" and condition == "static")


def engine_config(geometry: Geometry, condition: Condition,
                  detector: str = "mvt") -> FdiConfig:
    params = {**engine_parameters(geometry, condition.noise), **engine_settings(detector)}
    if condition.errors:
        params.update({k: v for k, v in ERRORS.items() if k != "noise_stddev"})
    return FdiConfig.from_parameters(params)


# --------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class Task:
    """One realisation (geometry, condition, sensor): its cases share the run to the fault."""

    geometry: str
    condition: str
    sensor: int
    cases: tuple[tuple[str, float | None], ...]
    detector: str = "mvt"


@dataclass(frozen=True)
class SequenceTask:
    geometry: str
    condition: str
    first: int  # the order starts from this sensor
    detector: str = "mvt"


def plan(quick: bool = False, detector: str = "mvt") -> tuple[list[Task], list[SequenceTask]]:
    """Every case (or the --quick subset: sizes 1.5 x and 1000 x only, glitches of 1000 x,
    one sequence per geometry and condition), for the engine's `detector`."""
    tasks: list[Task] = []
    seqs: list[SequenceTask] = []
    for cname in CONDITIONS:
        for gname in GEOMETRIES:
            geom = build_geometry(gname)
            for j in range(geom.n):
                cases: list[tuple[str, float | None]] = []
                for kind in KINDS.values():
                    if not applicable(kind.name, cname, geom.n):
                        continue
                    if kind.multiples is None:
                        cases.append((kind.name, None))
                        continue
                    mults = kind.multiples
                    if quick:
                        mults = tuple(m for m in mults if m in (MUST_DETECT, 1000.0))
                    cases += [(kind.name, m) for m in mults]
                tasks.append(Task(gname, cname, j, tuple(cases), detector))
            firsts = [0] if quick else list(range(geom.n))
            seqs += [SequenceTask(gname, cname, f, detector) for f in firsts]
    return tasks, seqs


def refusals(detector: str = "mvt", quick: bool = False) -> dict[str, str]:
    """Where the engine refuses the configuration `detector` (its ConfigError), keyed
    'geometry, condition' for the cases and sequences and 'field: geometry, errors, motion'
    for the field: parity_dimensions, for one, is refused without error priors (the clean
    and static conditions), since every direction is then as robust as any other. Those
    are not run, and the report says so."""
    out: dict[str, str] = {}
    for cname, cond in CONDITIONS.items():
        for gname in GEOMETRIES:
            try:
                engine_config(build_geometry(gname), cond, detector)
            except ConfigError as exc:
                out[f"{gname}, {cname}"] = str(exc)
    for gname, errors, mname in field_conditions.field_tasks(quick):
        try:
            field_conditions.field_config(build_geometry(gname), errors,
                                          field_conditions.field_motion(mname), detector)
        except ConfigError as exc:
            out[f"field: {gname}, {errors}, {mname}"] = str(exc)
    return out


# ------------------------------------------------------------------------------ running
def _nees(pairs: Sequence[tuple[int, StepResult]], truth: np.ndarray) -> list[float]:
    out = []
    for j, r in pairs:
        if r.rate is None or r.rate_covariance is None:
            continue
        e = r.rate - truth[j]
        out.append(float(e @ np.linalg.solve(r.rate_covariance, e)))
    return out


class Realisation(Run):
    """The healthy run of one task, and the engine at the fault start (its onset)."""

    def __init__(self, geometry: Geometry, condition: Condition, sim: Simulation,
                 errors: SensorErrors, noise_seed: np.random.SeedSequence, onset: int,
                 detector: str = "mvt") -> None:
        super().__init__(engine_config(geometry, condition, detector), stamps_of(sim.t),
                         sim.readings, onset)
        self.geometry = geometry
        self.condition = condition
        self.t = sim.t
        self.truth = sim.truth
        self.errors = errors
        self.noise_seed = noise_seed


def realise(gname: str, cname: str, tag: object, duration: float,
            fault_start: float, detector: str = "mvt") -> Realisation:
    geom = build_geometry(gname)
    cond = CONDITIONS[cname]
    err_seed, noise_seed = seed_sequence(gname, cname, tag).spawn(2)
    if cond.errors:
        errors = SensorErrors.draw(geom.n, np.random.default_rng(err_seed),
                                   ERRORS["misalignment_stddev"], ERRORS["scale_factor_stddev"],
                                   ERRORS["bias_stddev"])
    else:
        errors = SensorErrors.none(geom.n)
    sim = simulate(geom, rate_hz=RATE_HZ, duration=duration, noise_stddev=cond.noise,
                   errors=errors, motion=cond.motion, rng=np.random.default_rng(noise_seed))
    j0 = int(np.searchsorted(sim.t, fault_start - 1e-12))
    return Realisation(geom, cond, sim, errors, noise_seed, j0, detector)


def magnitude(kind: str, multiple: float, j: int, real: Realisation) -> float:
    """The fault size for a multiple of sensor j's limit (see the module docstring)."""
    cfg = real.config
    H = real.geometry.H
    sigma = real.condition.noise
    if kind in ("noise", "intermittent", "glitch"):
        return float(multiple * design_limits(cfg, H, sigma, 1)[0][j])
    b = float(multiple * design_limits(cfg, H, sigma)[0][j])
    if kind == "scale":
        rms = float(np.sqrt(np.mean((real.truth[real.onset:] @ H[j]) ** 2)))
        return b / rms
    return b  # bias rad/s; ramp rad/s per s


def _partner(j: int, real: Realisation) -> int:
    """The second sensor of a double fault on sensor j: the next in cyclic order."""
    return (j + 1) % real.geometry.n


def _simulated(real: Realisation, *faults: Fault) -> np.ndarray:
    sim = simulate(real.geometry, rate_hz=RATE_HZ, duration=real.t.size / RATE_HZ,
                   noise_stddev=real.condition.noise, errors=real.errors,
                   motion=real.condition.motion, faults=list(faults),
                   rng=np.random.default_rng(real.noise_seed))
    # the same seed: the healthy part is the realisation's, bit for bit
    assert np.array_equal(sim.readings[: real.onset], real.readings[: real.onset])
    return sim.readings


def fault_stream(kind: str, size: float | None, j: int, real: Realisation,
                 rng: np.random.Generator) -> tuple[list[tuple[int, int, Payload]], int]:
    """The epochs from the fault start as delivered, and how many the engine must reject."""
    sid = real.geometry.sensor_ids[j]
    start = float(real.t[real.onset])
    idx = range(real.onset, real.t.size)
    readings = real.readings
    if kind in ("bias", "ramp", "stuck", "noise", "scale", "intermittent"):
        readings = _simulated(real, Fault(sid, kind, start, size or 0.0))
    elif kind in DOUBLE_RATIOS:
        other = real.geometry.sensor_ids[_partner(j, real)]
        readings = _simulated(real, Fault(sid, "bias", start, size or 0.0),
                              Fault(other, "bias", start, (size or 0.0) * DOUBLE_RATIOS[kind]))
    elif kind in ("nan", "inf", "dropout", "glitch"):
        readings = readings.copy()
        stop = real.t.size
        if kind == "dropout":
            stop = real.onset + int(round(DROPOUT_S * RATE_HZ))
        elif kind == "glitch":
            stop = real.onset + real.config.glitch_samples
        if kind == "glitch":
            readings[real.onset:stop, j] += size or 0.0
        else:
            readings[real.onset:stop, j] = np.inf if kind == "inf" else np.nan
    stamps = real.stamps
    if kind == "missing":
        others = [i for i in range(real.geometry.n) if i != j]
        ids = real.geometry.sensor_ids
        stream: list[tuple[int, int, Payload]] = [
            (k, int(stamps[k]), {ids[i]: float(readings[k, i]) for i in others}) for k in idx]
        return stream, 0
    if kind != "late":
        return [(k, int(stamps[k]), readings[k]) for k in idx], 0
    # late: some messages are delivered 1 to 400 epochs after their turn, one twice
    keys = np.arange(real.onset, real.t.size, dtype=float)
    late = rng.random(keys.size) < LATE_SHARE
    delays = rng.choice([1, 2, 5, 20, 400], size=keys.size)
    keys[late] += delays[late] + 0.5
    order = [real.onset + int(i) for i in np.argsort(keys, kind="stable")]
    dup = int(rng.integers(real.onset + 1, real.t.size - 1))
    order.insert(order.index(dup) + 1, dup)
    expected, newest = 0, int(stamps[real.onset - 1]) if real.onset else -1
    for k in order:
        if int(stamps[k]) <= newest:
            expected += 1
        newest = max(newest, int(stamps[k]))
    return [(k, int(stamps[k]), readings[k]) for k in order], expected


def evaluate(kind: Kind, multiple: float | None, j: int, real: Realisation,
             pairs: list[tuple[int, StepResult]], rejected_expected: int,
             rejected: int, isolation_ratio: float) -> dict[str, Any]:
    """One case's record: detection, isolation, wrong isolations, rate NEES, pass."""
    sid = real.geometry.sensor_ids[j]
    start_ns = int(real.stamps[real.onset])
    pre_isolated = [s for e in real.prefix_events if e.kind == ISOLATED for s in e.sensors]
    events = [e for _, r in pairs for e in r.events]
    first = events[0] if events else None
    isolated_sets = [list(e.sensors) for e in events if e.kind == ISOLATED]
    excluded_now = [s for xs in isolated_sets for s in xs]
    faulty = {sid} if kind.expect == "isolate" else set()
    if kind.expect == "pair":
        faulty = {sid, real.geometry.sensor_ids[_partner(j, real)]}
    wrong = len([s for s in pre_isolated + excluded_now if s not in faulty])
    iso_at = next((k for k, (_, r) in enumerate(pairs)
                   if any(e.kind == ISOLATED and sid in e.sensors for e in r.events)), None)
    detected = first is not None
    must_detect = kind.expect in ("isolate", "pair") and (
        multiple is None or multiple >= MUST_DETECT)
    must_isolate = kind.expect == "isolate" and must_detect and (
        multiple is None or multiple >= MUST_DETECT * max(1.0, isolation_ratio))
    if kind.expect == "isolate":
        correct = iso_at is not None
        nees = _nees(pairs[iso_at + 1:], real.truth) if iso_at is not None else []
    elif kind.expect == "pair":  # no healthy sensor excluded; the rate after both are out
        correct = faulty <= set(excluded_now)
        last = max((k for k, (_, r) in enumerate(pairs) for e in r.events
                    if e.kind == ISOLATED), default=None)
        nees = _nees(pairs[last + 1:], real.truth) if correct and last is not None else []
    else:
        correct = not excluded_now and (kind.may_detect or not detected)
        nees = _nees(pairs, real.truth)
    missed = (must_detect and not detected) or (must_isolate and not correct)
    false_alarms = len(real.prefix_events)
    late_ok = True
    if kind.name == "late":
        late_ok = rejected == rejected_expected
        correct = correct and late_ok
    passed = wrong == 0 and not missed and false_alarms == 0 and \
        (kind.expect in ("isolate", "pair") or correct)
    delay = (first.stamp_ns - start_ns) / 1e9 if first is not None else None
    iso_delay = ((pairs[iso_at][1].stamp_ns - start_ns) / 1e9) if iso_at is not None else None
    return {
        "kind": kind.name, "sensor": sid, "multiple": multiple, "expect": kind.expect,
        "detected": detected, "detection_delay": delay, "isolation_delay": iso_delay,
        "first_event": None if first is None else first.kind,
        "isolated": isolated_sets, "wrong_isolations": wrong, "correct": bool(correct),
        "missed": bool(missed), "false_alarms": false_alarms,
        "must_detect": must_detect, "must_isolate": must_isolate,
        "rejected": rejected, "rejected_expected": rejected_expected,
        "nees_mean": float(np.mean(nees)) if nees else None,
        "nees_max": float(np.max(nees)) if nees else None, "nees_epochs": len(nees),
        "final_mode": pairs[-1][1].mode if pairs else None, "passed": bool(passed),
    }


def run_task(task: Task) -> list[dict[str, Any]]:
    """Every case of one task (runs in a worker process)."""
    cond = CONDITIONS[task.condition]
    real = realise(task.geometry, task.condition, task.sensor, cond.fault_start + AFTER,
                   cond.fault_start, task.detector)
    # the limits of the parity directions the configuration tests (parity_dimensions keeps
    # fewer: a direction left out takes its share of every fault with it)
    vis = float(design_shares(real.config, real.geometry.H)[0][task.sensor])
    mdf, iso = (float(x[task.sensor]) for x in design_limits(real.config, real.geometry.H,
                                                              cond.noise))
    out = []
    for kind_name, multiple in task.cases:
        kind = KINDS[kind_name]
        rng = np.random.default_rng(seed_sequence(task.geometry, task.condition, task.sensor,
                                                  kind_name, multiple))
        size = None if multiple is None else magnitude(kind_name, multiple, task.sensor, real)
        stream, expected = fault_stream(kind_name, size, task.sensor, real, rng)
        engine = real.engine()
        before = sum(engine.rejected.values())
        pairs = list(step_stream(engine, stream))
        rec = evaluate(kind, multiple, task.sensor, real, pairs, expected,
                       sum(engine.rejected.values()) - before, iso / mdf)
        rec.update(geometry=task.geometry, condition=task.condition, magnitude=size,
                   unit=kind.unit, mdf=mdf, isolation_limit=iso, visibility=vis,
                   seed=[SEED, task.geometry, task.condition, task.sensor, kind_name, multiple])
        out.append(rec)
    return out


def run_sequence(task: SequenceTask) -> dict[str, Any]:
    """Sensors fail one after the other down to two (see the module docstring)."""
    geom = build_geometry(task.geometry)
    cond = CONDITIONS[task.condition]
    n = geom.n
    cfg = engine_config(geom, cond, task.detector)
    # isolated by parity: n -> 4 (a step the remaining set cannot isolate by parity: NaN)
    order, sizes, passed_over = _sequence_order(geom, cond, cfg, task.first, n - 4)
    parity_steps = n - 4
    kinds = ["bias" if b is not None else "nan" for b in sizes] + ["nan", "missing"]
    starts = [cond.fault_start + SEQUENCE_SPACING * i for i in range(len(kinds))]
    duration = starts[-1] + SEQUENCE_SPACING
    real = realise(task.geometry, task.condition, f"sequence-{task.first}", duration,
                   starts[0], task.detector)
    faults = [Fault(geom.sensor_ids[i], "bias", starts[k], b)
              for k, (i, b) in enumerate(zip(order[:parity_steps], sizes, strict=True))
              if b is not None]
    sim = simulate(geom, rate_hz=RATE_HZ, duration=duration, noise_stddev=cond.noise,
                   errors=real.errors, motion=cond.motion, faults=faults,
                   rng=np.random.default_rng(real.noise_seed))
    assert np.array_equal(sim.readings[: real.onset], real.readings[: real.onset])
    readings = sim.readings.copy()
    t = real.t
    i_nan, i_missing = order[parity_steps], order[parity_steps + 1]
    for k, kind in enumerate(kinds[:-1]):
        if kind == "nan":
            readings[t >= starts[k] - 1e-12, order[k]] = np.nan
    gone = t >= starts[-1] - 1e-12
    ids = geom.sensor_ids
    stream: list[tuple[int, int, Payload]] = []
    for k in range(real.onset, t.size):
        if gone[k]:
            stream.append((k, int(real.stamps[k]),
                           {ids[i]: float(readings[k, i]) for i in range(n) if i != i_missing}))
        else:
            stream.append((k, int(real.stamps[k]), readings[k]))
    pairs = list(step_stream(real.engine(), stream))
    start_ns = [T0_NS + int(round(s * 1e9)) for s in starts]
    iso = [(r.stamp_ns, e.sensors) for _, r in pairs for e in r.events if e.kind == ISOLATED]
    iso_by_sensor = {s: ns for ns, ss in iso for s in ss}
    steps = _sequence_steps(n, ids, order, kinds, starts, start_ns, iso_by_sensor, pairs,
                            cfg.missing_timeout)
    expected_sensors = [ids[i] for i in order]
    pre_iso = [e.sensors for e in real.prefix_events if e.kind == ISOLATED]
    wrong = len([s for ss in pre_iso for s in ss]) + len(
        [s for _, ss in iso for s in ss if s not in expected_sensors])
    modes: list[str] = []
    for _, r in pairs:
        if not modes or modes[-1] != r.mode:
            modes.append(r.mode)
    expected_modes = list(dict.fromkeys(_mode_for(m) for m in range(n, 1, -1)))
    # three gyros, all reporting: from the NaN sensor's exclusion to the last fault
    three_from = iso_by_sensor.get(ids[i_nan])
    three = [(j, r) for j, r in pairs if three_from is not None
             and three_from < r.stamp_ns < start_ns[-1]]
    nees = _nees(three, sim.truth)
    three_with_rate = sum(r.rate is not None for _, r in three)
    # fewer than three healthy or reporting: never a rate
    rate_below = sum(r.rate is not None for _, r in pairs if r.stamp_ns >= start_ns[-1])
    passed = (all(s["ok"] for s in steps) and wrong == 0 and modes == expected_modes
              and bool(three) and three_with_rate == len(three) and rate_below == 0
              and not real.prefix_events)
    return {"geometry": task.geometry, "condition": task.condition,
            "order": expected_sensors, "kinds": kinds, "passed_over": passed_over,
            "steps": steps, "modes": modes,
            "expected_modes": expected_modes, "wrong_isolations": wrong,
            "false_alarms": len(real.prefix_events),
            "three_gyro_epochs": len(three), "three_gyro_epochs_with_rate": three_with_rate,
            "three_gyro_nees_mean": float(np.mean(nees)) if nees else None,
            "three_gyro_nees_max": float(np.max(nees)) if nees else None,
            "rate_epochs_below_three": rate_below, "passed": bool(passed)}


def _sequence_order(geom: Geometry, cond: Condition, cfg: FdiConfig, first: int,
                    parity_steps: int) -> tuple[list[int], list[float | None], list[str]]:
    """Which sensors fail, in order, and the bias sizes of the parity steps: from `first`
    on, cyclically, the next sensor the remaining set can isolate at all in the directions
    the configuration tests (the ones it cannot are passed over), at SEQUENCE_MULTIPLE times
    its isolation limit; where it can isolate none (parity_dimensions keeping too few
    directions), the next sensor reads NaN (size None); then two more."""
    n = geom.n
    cyclic = [(first + i) % n for i in range(n)]
    active = list(range(n))
    order: list[int] = []
    sizes: list[float | None] = []
    passed_over: list[str] = []
    for _ in range(parity_steps):
        H = geom.H[active]
        shares = design_shares(cfg, H)[1]
        iso = design_limits(cfg, H, cond.noise)[1]
        pick = None
        for i in cyclic:
            if i in active and shares[active.index(i)] >= MIN_SHARE:
                pick = i
                break
            if i in active and geom.sensor_ids[i] not in passed_over:
                passed_over.append(geom.sensor_ids[i])
        if pick is None:
            pick = next(i for i in cyclic if i in active)
            sizes.append(None)
        else:
            sizes.append(float(SEQUENCE_MULTIPLE * iso[active.index(pick)]))
        order.append(pick)
        active.remove(pick)
    order += [i for i in cyclic if i in active][:2]
    return order, sizes, passed_over


def _sequence_steps(n: int, ids: Sequence[str], order: list[int], kinds: list[str],
                    starts: list[float], start_ns: list[int], iso_by_sensor: dict[str, int],
                    pairs: Sequence[tuple[int, StepResult]],
                    timeout: float) -> list[dict[str, Any]]:
    """Each step of a sequence judged: isolated within its bound (a parity fault within
    PARITY_BOUND, a silent gyro at missing_timeout), and the redundancy mode after it."""
    steps = []
    for step, (i, kind) in enumerate(zip(order, kinds, strict=True)):
        sid = ids[i]
        at = iso_by_sensor.get(sid)
        delay = None if at is None else (at - start_ns[step]) / 1e9
        if kind == "bias":
            bound = (0.0, PARITY_BOUND)
        else:
            bound = (timeout - 1e-9, timeout + 2.0 / RATE_HZ + 1e-9)
        mode_after = None
        if at is not None:
            mode_after = next(r.mode for _, r in pairs if r.stamp_ns >= at)
        expected_mode = _mode_for(n - step - 1)
        ok = delay is not None and bound[0] <= delay <= bound[1] and mode_after == expected_mode
        steps.append({"sensor": sid, "kind": kind, "start": starts[step], "delay": delay,
                      "bound": list(bound), "mode_after": mode_after,
                      "expected_mode": expected_mode, "ok": bool(ok)})
    return steps


def _mode_for(healthy: int) -> str:
    from ..core.reconfiguration import redundancy_mode

    return redundancy_mode(healthy)


# ---------------------------------------------------------------------------- reporting
ROW_KEYS = ("kind", "geometry", "condition")


def rows_of(cases: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per fault type x geometry x condition."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for c in cases:
        groups.setdefault(tuple(c[k] for k in ROW_KEYS), []).append(c)
    order = {k: i for i, k in enumerate(KINDS)}
    gorder = {k: i for i, k in enumerate(GEOMETRIES)}
    corder = {k: i for i, k in enumerate(CONDITIONS)}
    rows = []
    for key in sorted(groups, key=lambda k: (order[k[0]], gorder[k[1]], corder[k[2]])):
        cs = groups[key]
        delays = [c["detection_delay"] for c in cs if c["detection_delay"] is not None]
        nees = [c["nees_mean"] for c in cs if c["nees_mean"] is not None]
        rows.append({
            **dict(zip(ROW_KEYS, key, strict=True)), "expect": cs[0]["expect"],
            "cases": len(cs), "detected": sum(c["detected"] for c in cs),
            "correct": sum(c["correct"] for c in cs),
            "wrong_isolations": sum(c["wrong_isolations"] for c in cs),
            "missed": sum(c["missed"] for c in cs),
            "false_alarms": sum(c["false_alarms"] > 0 for c in cs),
            "median_delay": statistics.median(delays) if delays else None,
            "max_nees": max(nees) if nees else None,
            "failed": sum(not c["passed"] for c in cs),
        })
    return rows


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    head = ("| fault | geometry | errors | cases | detected | correctly isolated | "
            "wrong isolations | missed | median detection delay (ms) | "
            "max rate NEES | false alarms | pass |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            f"| {r['kind']} | {r['geometry']} | {r['condition']} | {r['cases']} | "
            f"{r['detected']} | {r['correct']}{'' if r['expect'] == 'isolate' else '*'} | "
            f"{r['wrong_isolations']} | {r['missed']} | "
            f"{_fmt(None if r['median_delay'] is None else 1e3 * r['median_delay'], '.0f')} | "
            f"{_fmt(r['max_nees'], '.2f')} | {r['false_alarms']} | "
            f"{'yes' if not r['failed'] else 'NO (' + str(r['failed']) + ')'} |")
    lines.append("")
    lines.append("Missed: not detected at or above 1.5 x the MDF, or not isolated at or above "
                 "1.5 x the isolation limit (sizeless faults: either). `*` dropout, glitch, "
                 "late: 'correctly isolated' counts cases where nothing was excluded (and, for "
                 "dropout and late, nothing detected; for late, every late message rejected). "
                 "Max rate NEES: the largest per-case mean over the epochs after the exclusion "
                 "(about 3 when the covariance is right). False alarms: cases with an event "
                 "before the fault.")
    return "\n".join(lines)


def format_sequences(seqs: Sequence[dict[str, Any]]) -> str:
    lines = ["| geometry | errors | order | exclusion delays (ms) | modes ok | three-gyro "
             "NEES | rate below three | wrong | pass |", "|" + "---|" * 9]
    for s in seqs:
        delays = ", ".join(_fmt(None if st["delay"] is None else 1e3 * st["delay"], ".0f")
                           for st in s["steps"])
        lines.append(
            f"| {s['geometry']} | {s['condition']} | {' '.join(x[5:] for x in s['order'])} | "
            f"{delays} | {'yes' if s['modes'] == s['expected_modes'] else 'NO'} | "
            f"{_fmt(s['three_gyro_nees_mean'], '.2f')} | {s['rate_epochs_below_three']} | "
            f"{s['wrong_isolations']} | {'yes' if s['passed'] else 'NO'} |")
    return "\n".join(lines)


def summary_of(cases: Sequence[dict[str, Any]], seqs: Sequence[dict[str, Any]],
               fields: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    healthy = [f for f in fields if f["case"] == "healthy"]
    faulty = [f for f in fields if f["case"] != "healthy"]
    return {
        "field_cases": len(fields), "field_passed": sum(f["passed"] for f in fields),
        "field_false_alarms": sum(f["alarms"] for f in healthy),
        "field_healthy_excluded": sum(len(f["excluded"]) for f in healthy),
        "field_wrong_isolations": sum(len(f["wrong"]) for f in faulty),
        "field_missed": sum(f.get("must_isolate", True) and (
            f["isolation_delay"] is None or f["isolation_delay"] > f["bound"]) for f in faulty),
        "cases": len(cases), "passed": sum(c["passed"] for c in cases),
        "wrong_isolations": sum(c["wrong_isolations"] for c in cases),
        "missed_above_mdf": sum(c["missed"] for c in cases),
        "cases_with_false_alarms": sum(c["false_alarms"] > 0 for c in cases),
        "sequences": len(seqs), "sequences_passed": sum(s["passed"] for s in seqs),
        "sequence_wrong_isolations": sum(s["wrong_isolations"] for s in seqs),
    }


def passed(s: dict[str, Any]) -> bool:
    """Every case, sequence and field case of a summary passed."""
    return s["passed"] == s["cases"] and s["sequences_passed"] == s["sequences"] and \
        s.get("field_passed", 0) == s.get("field_cases", 0)


def format_summary(s: dict[str, Any], seconds: float) -> str:
    ok = passed(s)
    return (f"{'PASS' if ok else 'FAIL'}: {s['passed']}/{s['cases']} cases passed, "
            f"{s['wrong_isolations']} wrong isolations, {s['missed_above_mdf']} missed (at or "
            f"above {MUST_DETECT:g} x the MDF or the isolation limit), "
            f"{s['cases_with_false_alarms']} with false alarms; "
            f"sequences {s['sequences_passed']}/{s['sequences']} passed "
            f"({s['sequence_wrong_isolations']} wrong isolations); field "
            f"{s['field_passed']}/{s['field_cases']} passed ({s['field_false_alarms']} false "
            f"alarms, {s['field_healthy_excluded']} healthy gyros excluded, "
            f"{s['field_wrong_isolations']} wrong isolations, {s['field_missed']} missed); "
            + (f"{s['refused']} geometry x condition or field runs refused by the "
               "configuration, not run; " if s.get("refused") else "")
            + f"{seconds:.0f} s")


def limits() -> dict[str, Any]:
    """Per geometry and condition: 1 - A_jj and the k = 50 and k = 1 limits per sensor."""
    out: dict[str, Any] = {}
    defaults = FdiConfig(geometry=build_geometry("cone5"), noise_stddev=1.0)
    for gname in GEOMETRIES:
        g = build_geometry(gname)
        out[gname] = {"sensor_ids": list(g.sensor_ids),
                      "visibility": [float(v) for v in g.fault_visibility]}
        for cname, cond in CONDITIONS.items():
            if cname == "static":
                continue  # same noise as clean
            out[gname][f"mdf_{cname}"] = [float(x) for x in detection_limit(
                g.H, cond.noise, defaults.window, defaults.false_alarm_probability)]
            out[gname][f"snapshot_limit_{cname}"] = [float(x) for x in detection_limit(
                g.H, cond.noise, 1, defaults.false_alarm_probability)]
    return out


def format_limits(lim: dict[str, Any]) -> str:
    lines = []
    for gname, d in lim.items():
        vis = ", ".join(f"{v:.3f}" for v in d["visibility"])
        mdf = ", ".join(f"{x / PAPER_NOISE:.2f}" for x in d["mdf_clean"])
        lines.append(f"{gname}: 1 - A_jj = {vis}; MDF (k = 50) in sigma = {mdf}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------- main
def run_campaign(quick: bool = False, jobs: int = 2, progress: bool = True,
                 detector: str = "mvt", scheduler: Any = None) -> dict[str, Any]:
    """Run the plan over `jobs` processes, or on the Dask cluster of `scheduler` (an address
    or a ``distributed.Client``), with the engine's `detector`; returns the JSON document
    (its cases the same either way)."""
    refused = refusals(detector, quick)
    tasks, seq_tasks = plan(quick, detector)
    tasks = [t for t in tasks if f"{t.geometry}, {t.condition}" not in refused]
    seq_tasks = [t for t in seq_tasks if f"{t.geometry}, {t.condition}" not in refused]
    field_tasks = [(*ft, seed, detector) for seed in ((0,) if quick else FIELD_SEEDS)
                   for ft in field_conditions.field_tasks(quick)
                   if f"field: {', '.join(ft)}" not in refused]
    # the longest tasks first (the 30-minute drift, then the compensated ones), so that the
    # pool ends evenly
    field_tasks.sort(key=lambda ft: ft[2] != "drift30")
    tasks.sort(key=lambda t: (t.condition != "errors", t.geometry, t.sensor))
    work: list[tuple[str, Any]] = [*(("field", ft) for ft in field_tasks),
                                   *(("case", t) for t in tasks),
                                   *(("seq", s) for s in seq_tasks)]
    t0 = time.perf_counter()
    results = run_pool(_work, work, jobs, desc=PROG, unit="case", progress=progress,
                       weights=[len(x.cases) if w == "case" else 1 for w, x in work],
                       scheduler=scheduler)
    cases: list[dict[str, Any]] = []
    seqs: list[dict[str, Any]] = []
    fields: list[dict[str, Any]] = []
    for (what, _), res in zip(work, results, strict=True):
        if what == "field":
            fields += res
        elif what == "case":
            cases += res
        else:
            seqs.append(res)
    kind_order = {k: i for i, k in enumerate(KINDS)}
    cases.sort(key=lambda c: (c["condition"], c["geometry"], c["sensor"],
                              kind_order[c["kind"]], c["multiple"] or 0.0))
    seqs.sort(key=lambda s: (s["condition"], s["geometry"], s["order"]))
    forder = {k: i for i, k in enumerate(field_conditions.MOTIONS)}
    gorder = {k: i for i, k in enumerate(GEOMETRIES)}
    fields.sort(key=lambda f: (gorder[f["geometry"]], f["errors"], forder[f["motion"]],
                               f["seed"], f["case"] != "healthy", f["case"]))
    seconds = time.perf_counter() - t0
    return {
        "schema": SCHEMA_VERSION, "quick": quick, "jobs": jobs, "seconds": seconds,
        "scheduler": None if scheduler is None else str(getattr(
            scheduler, "scheduler_address", None) or scheduler),
        "settings": {"rate_hz": RATE_HZ, "after_fault_s": AFTER, "multiples": list(MULTIPLES),
                     "must_detect_multiple": MUST_DETECT, "detection_power": POWER,
                     "seed": SEED, "detector": detector,
                     "conditions": {k: c.describe() for k, c in CONDITIONS.items()},
                     "field_motions": {k: m.description
                                       for k, m in field_conditions.MOTIONS.items()},
                     "field_errors": field_conditions.ERROR_LEVELS,
                     "field_noise": field_conditions.NOISE,
                     "field_seeds": [0] if quick else list(FIELD_SEEDS)},
        "limits": limits(),
        "cases": cases, "rows": rows_of(cases), "sequences": seqs, "field": fields,
        "refused": refused, "summary": {**summary_of(cases, seqs, fields),
                                        "refused": len(refused)},
    }


def _work(item: tuple[str, Any]) -> Any:
    """One item of the campaign's work (in a worker process): a field task, a task's cases
    or a sequence."""
    what, task = item
    if what == "field":
        return _field_task(task)
    return run_task(task) if what == "case" else run_sequence(task)


def _field_task(ft: tuple[str, str, str, int, str]) -> list[dict[str, Any]]:
    gname, errors, mname, seed, detector = ft
    cases = field_conditions.run_field_task(gname, errors, mname, seed=seed, detector=detector)
    return [{**c, "seed": seed} for c in cases]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=plain_text("\n".join(__doc__.splitlines()[2:])))
    ap.add_argument("--quick", action="store_true",
                    help="a subset: sizes 1.5x and 1000x only, one sequence per geometry "
                    "and condition")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on the Dask distributed cluster of this scheduler (for example "
                    "tcp://10.0.0.5:8786) instead of --jobs local processes")
    ap.add_argument("--detector", choices=("mvt", "glt", "glr"), default="mvt",
                    help="the engine's detector (mvt)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="an FDI parameter for every case (repeatable), e.g. "
                         "parity_widening=per_direction or parity_dimensions=2")
    ap.add_argument("--json", type=Path, help="also write every case and row as JSON here")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs must be at least 1")
    detector = ";".join([args.detector, *args.set])
    # a typo must not cost a whole campaign: refused everywhere, it is not run at all
    refused = refusals(detector, args.quick)
    if len(refused) == len(CONDITIONS) * len(GEOMETRIES) + len(
            field_conditions.field_tasks(args.quick)):
        ap.error(f"--set: {next(iter(refused.values()))}")
    if args.json:
        try:  # before the computation: a long run must not end in a traceback
            check_writable(args.json, "--json")
        except ConfigError as exc:
            fail(PROG, str(exc))
    args_given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "-m", f"skewed_imu_fdi.tools.{PROG}", *args_given])
    with scheduler_client(PROG, args.scheduler) as client:
        doc = run_campaign(args.quick, args.jobs, not args.no_progress, detector,
                           scheduler=client)
    doc["command"] = command
    print(f"command: {command}")
    for name, desc in doc["settings"]["conditions"].items():
        print(f"{name}: {desc}")
    print(format_limits(doc["limits"]))
    print()
    print(format_table(doc["rows"]))
    print()
    print(format_sequences(doc["sequences"]))
    print()
    print("Field conditions (tools/field.py), noise 1e-4 rad/s, 200 Hz:")
    print(field_conditions.format_field(doc["field"]))
    print()
    for where, why in doc["refused"].items():
        print(f"not run, the engine refuses this configuration there: {where}: {why}")
    print(format_summary(doc["summary"], doc["seconds"]))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0 if passed(doc["summary"]) else 1


if __name__ == "__main__":
    sys.exit(main())
