"""Fuzz (issue 11): random mutations of valid rate messages through the same path fdi_node
and replay take (NameMapper, then the engine), seeded.

Mutations, each on about 2 % of the messages: names dropped, duplicated, unknown or
reordered; velocity[] cut short; one value replaced by NaN, ±inf, a denormal, 1e308, 1e160,
1e5, its negative or itself plus 1 rad/s; the stamp moved anywhere in int32 seconds
(negative included); a message delivered twice, or after the next one.

What must hold, at every epoch: no exception; no NaN or infinite test statistic; every
published rate within its covariance, e'P⁻¹e below 100 (χ²(3) exceeds 100 with probability
2e-21: a rate that fails it carries a corrupted value); and no gyro excluded, since none of
them is faulty: every corruption is of one message.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import T0_NS, config, run_sim
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.core.inputs import NameMapper
from skewed_imu_fdi.sim.sensor_model import Motion

DT = 5_000_000
NEES_BOUND = 100.0
VALUES = (np.nan, np.inf, -np.inf, 5e-324, 1e308, 1e160, 1e5)


def _mutate(rng: np.random.Generator, names: list[str], values: np.ndarray,
            stamp: int) -> tuple[list[str], list[float], int]:
    names, values = list(names), list(values)
    kind = int(rng.integers(8))
    i = int(rng.integers(len(names)))
    if kind == 0:
        del names[i], values[i]
    elif kind == 1:
        names[i] = names[(i + 1) % len(names)]
    elif kind == 2:
        names[i] = "gyro_99"
    elif kind == 3:
        order = rng.permutation(len(names))
        names, values = [names[k] for k in order], [values[k] for k in order]
    elif kind == 4:
        values = values[: int(rng.integers(len(values)))]
    elif kind == 5:
        values[i] = float(rng.choice(VALUES))
    elif kind == 6:
        values[i] = -values[i] if rng.random() < 0.5 else values[i] + 1.0
    else:
        stamp = int(rng.integers(-(2**31), 2**31)) * 1_000_000_000 + int(rng.integers(10**9))
    return names, values, stamp


@pytest.mark.parametrize(("compensation", "epochs"), [("off", 250_000), ("on", 50_000)])
def test_mutated_messages_never_crash_never_give_a_wrong_rate(compensation: str,
                                                              epochs: int) -> None:
    kw = {} if compensation == "off" else {"misalignment_stddev": 1e-4,
                                           "scale_factor_stddev": 1e-4, "bias_stddev": 1e-6}
    cfg = config("dodecahedron6", **kw)
    motion = Motion("sinusoid", amplitude=(0.5, 0.3, 0.2), frequency=(0.3, 0.5, 0.7))
    sim = run_sim(cfg.geometry, seed=11, duration=epochs * DT / 1e9, motion=motion)
    ids = list(cfg.sensor_ids)
    rng = np.random.default_rng(20261215)
    mapper = NameMapper(ids)
    engine = FdiEngine(cfg)
    delivered: list[tuple[int, int, list[str], list[float]]] = []
    held = None
    for j in range(sim.t.size):
        names, values, stamp = ids, list(sim.readings[j]), T0_NS + j * DT
        if rng.random() < 0.02:
            names, values, stamp = _mutate(rng, names, np.asarray(values), stamp)
        msg = (j, stamp, names, values)
        if held is not None:  # a message delivered after the next one
            delivered += [msg, held]
            held = None
            continue
        r = rng.random()
        if r < 0.002:
            held = msg
        elif r < 0.004:
            delivered += [msg, msg]  # twice
        else:
            delivered.append(msg)
    worst = 0.0
    published = 0
    for j, stamp, names, values in delivered:
        m, problem, kind = mapper.to_array(names, values)
        res = engine.reject(stamp, problem, kind) if m is None else engine.step_array(stamp, m)
        assert np.all(np.isfinite(engine.tested.snapshot_statistics)), j
        assert np.all(np.isfinite(engine.tested.statistics)), j
        if res.rate is not None:
            e = res.rate - sim.truth[j]
            nees = float(e @ np.linalg.solve(res.rate_covariance, e))
            assert np.isfinite(nees) and nees < NEES_BOUND, (j, nees, res.reason)
            worst = max(worst, nees)
            published += 1
    assert engine.excluded_ids == [], engine.exclusion_log
    # a corrupted value the snapshot test sees is a detected fault until the episode clears
    # (clear_epochs: one window), and no rate goes out meanwhile: with 2 % of the messages
    # mutated (a quarter of them in a value), about 84 % of the epochs keep a rate
    assert published > 0.75 * epochs
    # every kind of bad message was met, and counted rather than raised
    assert {"bad_stamp", "duplicate_stamp", "stamp_backwards", "duplicate_names",
            "unknown_names", "wrong_length"} <= set(engine.rejected)
    assert engine.gate.nonphysical and engine.gate.missing


BOUNDS = [
    {},
    {"window": 1, "glitch_samples": 0},
    {"max_gap": 1e-3, "missing_timeout": 1e-3, "intermittent_period": 1e-3},
    {"max_gap": 3600.0, "missing_timeout": 3600.0, "intermittent_period": 3600.0},
    {"threshold_scale": 0.01},
    {"threshold_scale": 1e6, "false_alarm_probability": 1e-15},
    {"detector": "glr", "glr_window": 2},
]


@pytest.mark.parametrize("bounds", BOUNDS, ids=lambda b: ",".join(b) or "defaults")
def test_stamp_steps_and_bursts_at_the_parameter_bounds(bounds: dict) -> None:
    """Steps back (alone, and followed: a clock that restarted), runs of one repeated stamp,
    bursts of lost messages, under parameters at their bounds: no exception, no NaN
    statistic, no rate outside its covariance bound, and the array summary never OK on an
    epoch that gives no rate."""
    from skewed_imu_fdi.outputs.reporting import OK, diagnostic_statuses

    cfg = config("dodecahedron6", **bounds)
    epochs = 20_000
    sim = run_sim(cfg.geometry, seed=12, duration=epochs * DT / 1e9)
    rng = np.random.default_rng(20261224)
    engine = FdiEngine(cfg)
    offset, j, silent_ok = 0, 0, []
    while j < epochs:
        r = rng.random()
        if r < 0.001:  # the clock goes back (0.1 s to an hour) and stays
            offset -= int(rng.uniform(0.1, 3600.0) * 1e9)
        elif r < 0.002:  # one message stamped in the past
            engine.step_array(T0_NS + offset + j * DT - int(rng.uniform(0.01, 100) * 1e9),
                              sim.readings[j])
        elif r < 0.003:  # a run of one repeated stamp
            for _ in range(int(rng.integers(2, 200))):
                res = engine.step_array(T0_NS + offset + j * DT, sim.readings[j])
                _check(engine, res, sim.truth[j], cfg, silent_ok, diagnostic_statuses, OK)
        elif r < 0.005:  # a burst lost
            j += int(rng.integers(2, 400))
            continue
        stamp = T0_NS + offset + j * DT
        res = engine.step_array(stamp, sim.readings[j])
        _check(engine, res, sim.truth[j], cfg, silent_ok, diagnostic_statuses, OK)
        j += 1
    assert not silent_ok, silent_ok[:5]
    if cfg.inputs.max_gap * 1e9 > DT:  # (below the sample period every epoch is a jump ahead)
        assert engine.time_restarts > 0 and engine.gate.lost > 0
    else:
        assert sum(engine.rejected.values()) == engine.sample  # all but the first refused


def _check(engine: FdiEngine, res, truth: np.ndarray, cfg, silent_ok: list,
           statuses, ok: int) -> None:
    assert np.all(np.isfinite(engine.tested.statistics))
    assert np.all(np.isfinite(engine.tested.snapshot_statistics))
    if res.rate is not None:
        e = res.rate - truth
        assert float(e @ np.linalg.solve(res.rate_covariance, e)) < NEES_BOUND
        return
    summary = statuses(engine.status(), cfg, "fdi_node",
                       input_problem="" if res.accepted else res.reason)[-1]
    if summary.level == ok:
        silent_ok.append((res.sample, res.reason, summary.message))
