"""The fault campaign's runs (`campaign`): seeded realisations of a condition, every fault
kind injected into them from the fault's onset, what the engine made of it (detection,
isolation, the rate's consistency), and the sequences of faults down to the last sensors."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.engine import FdiConfig
from ..core.geometry import Geometry
from ..core.results import ISOLATED, StepResult
from ..sim.sensor_model import Fault, SensorErrors, Simulation, simulate
from .campaign_plan import (
    AFTER,
    CONDITIONS,
    DOUBLE_RATIOS,
    DROPOUT_S,
    ERRORS,
    KINDS,
    LATE_SHARE,
    MIN_SHARE,
    MUST_DETECT,
    PARITY_BOUND,
    RATE_HZ,
    SEQUENCE_MULTIPLE,
    SEQUENCE_SPACING,
    Condition,
    Kind,
    SequenceTask,
    Task,
    engine_config,
)
from .limits import design_limits, design_shares
from .montecarlo import (
    SEED,
    T0_NS,
    Payload,
    Run,
    build_geometry,
    seed_sequence,
    stamps_of,
    step_stream,
)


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
            stop = real.onset + real.config.isolation.glitch_samples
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
                            cfg.inputs.missing_timeout)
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


