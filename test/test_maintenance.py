"""Maintenance without a restart: a gyro excluded by hand, and a repaired or replaced gyro
readmitted (its compensation states restarted), in the engine."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import SIGMA, T0_NS, config, run_sim
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.core.geometry import Geometry, dodecahedron6
from skewed_imu_fdi.sim.sensor_model import Fault

GEO = Geometry.from_parameters(*dodecahedron6())


def feed(engine: FdiEngine, readings: np.ndarray, start: int = 0) -> list:
    return [engine.step_array(T0_NS + (start + j) * 5_000_000, readings[j])
            for j in range(readings.shape[0])]


def test_a_hand_exclusion_takes_the_gyro_out_and_says_why() -> None:
    engine = FdiEngine(config())
    sim = run_sim(GEO, seed=1, duration=2.0)
    feed(engine, sim.readings[:200])
    assert engine.exclude_by_hand(["gyro_3"]) == ["gyro_3"]
    assert engine.exclude_by_hand(["gyro_3"]) == []  # already out
    results = feed(engine, sim.readings[200:], start=200)
    assert engine.excluded_ids == ["gyro_3"] and engine.mode == "single_isolation"
    status = engine.status()
    assert status.exclusions["gyro_3"][1] == "excluded by hand"
    assert not [e for r in results for e in r.events]
    for r, w in zip(results, sim.truth[200:], strict=True):  # the rate from the other five
        e = r.rate - w
        assert float(e @ np.linalg.solve(r.rate_covariance, e)) < 30.0
    with pytest.raises(KeyError):
        engine.exclude_by_hand(["gyro_9"])


@pytest.mark.parametrize("compensation", [False, True])
def test_a_repaired_gyro_is_readmitted(compensation: bool) -> None:
    errors = {"misalignment_stddev": 1e-4, "scale_factor_stddev": 1e-4,
              "bias_stddev": 3 * SIGMA} if compensation else {}
    engine = FdiEngine(config(**errors))
    fault = Fault("gyro_2", "bias", 1.0, 40 * SIGMA, end=3.0)  # replaced at 3 s
    sim = run_sim(GEO, [fault], seed=2, duration=6.0)
    feed(engine, sim.readings[:600])  # to 3 s: detected and isolated
    assert engine.excluded_ids == ["gyro_2"]
    flt = engine.filter
    if compensation:
        assert flt is not None
        own = np.flatnonzero(flt.layout.owner == 1)
        others = np.flatnonzero(flt.layout.owner != 1)
        kept = flt.P[np.ix_(others, others)].copy()
    assert engine.readmit(["gyro_2"]) == ["gyro_2"]
    if compensation:  # its states restarted: zero, at their priors, uncorrelated
        assert flt is not None
        np.testing.assert_array_equal(flt.x[own], 0.0)
        np.testing.assert_array_equal(flt.P[np.ix_(own, own)], np.diag(flt.layout.P0[own]))
        np.testing.assert_array_equal(flt.P[np.ix_(own, others)], 0.0)
        np.testing.assert_array_equal(flt.P[np.ix_(others, others)], kept)  # the rest kept
    assert engine.readmit(["gyro_2"]) == []
    assert engine.excluded_ids == [] and engine.mode == "double_isolation"
    assert engine.states[1] == "healthy"
    results = feed(engine, sim.readings[600:], start=600)
    # healthy again: no event, and the rate from all six
    assert not [e for r in results for e in r.events]
    assert engine.excluded_ids == []
    if compensation:  # and learnt again what parity sees of it
        assert flt is not None
        assert np.all(np.isfinite(flt.P)) and np.trace(flt.P[np.ix_(own, own)]) < 0.9 * \
            np.sum(flt.layout.P0[own])


def test_readmitting_a_gyro_that_is_still_faulty_isolates_it_again() -> None:
    engine = FdiEngine(config())
    sim = run_sim(GEO, [Fault("gyro_5", "bias", 0.5, 40 * SIGMA)], seed=4, duration=3.0)
    feed(engine, sim.readings[:300])
    assert engine.excluded_ids == ["gyro_5"]
    engine.readmit(["gyro_5"])
    results = feed(engine, sim.readings[300:], start=300)
    isolated = [e.sensors for r in results for e in r.events if e.kind == "isolated"]
    assert isolated == [("gyro_5",)]


COMP = {"misalignment_stddev": 1e-4, "scale_factor_stddev": 1e-4, "bias_stddev": 3 * SIGMA}


@pytest.mark.parametrize("at", range(1000, 1010))
def test_a_hand_exclusion_with_compensation_at_any_point_of_the_filter_cycle(at: int) -> None:
    engine = FdiEngine(config(**COMP))
    sim = run_sim(GEO, seed=6, duration=6.0)
    feed(engine, sim.readings[:at])
    assert not engine.calibrating
    engine.exclude_by_hand(["gyro_3"])
    results = feed(engine, sim.readings[at:at + 200], start=at)
    assert all(r.rate is not None for r in results[1:])
    assert not [e for r in results for e in r.events]


def test_a_gyro_readmitted_still_faulty_with_compensation_is_isolated_again() -> None:
    sim = run_sim(GEO, [Fault("gyro_5", "bias", 6.0, 40 * SIGMA)], seed=4, duration=14.0)
    engine = FdiEngine(config(**COMP))
    feed(engine, sim.readings[:1600])
    assert engine.excluded_ids == ["gyro_5"]
    engine.readmit(["gyro_5"])
    results = feed(engine, sim.readings[1600:2800], start=1600)
    assert [e.sensors for r in results for e in r.events if e.kind == "isolated"] == \
        [("gyro_5",)]
    assert "still faulty" in engine.status().exclusions["gyro_5"][1]


def test_a_hand_exclusion_that_explains_a_detection_ends_it() -> None:
    sim = run_sim(GEO, [Fault("gyro_2", "bias", 1.0, 8 * SIGMA)], seed=7, duration=3.0)
    engine = FdiEngine(config())
    results = []
    for j in range(sim.t.size):
        r = engine.step_array(T0_NS + j * 5_000_000, sim.readings[j])
        results.append(r)
        if any(e.kind == "detected" for e in r.events):
            engine.exclude_by_hand(["gyro_2"])
            break
    assert not engine.detected  # the episode ends: the rate is not withheld
    rest = feed(engine, sim.readings[len(results):], start=len(results))
    assert all(r.rate is not None for r in rest)
