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
    assert engine.readmit(["gyro_2"]) == ["gyro_2"]
    assert engine.readmit(["gyro_2"]) == []
    assert engine.excluded_ids == [] and engine.mode == "double_isolation"
    assert engine.states[1] == "healthy"
    results = feed(engine, sim.readings[600:], start=600)
    # healthy again: no event, and the rate from all six
    assert not [e for r in results for e in r.events]
    assert engine.excluded_ids == []
    if compensation:
        flt = engine.filter
        assert flt is not None
        own = np.flatnonzero(flt.owner == 1)
        assert own.size and np.all(np.isfinite(flt.P[np.ix_(own, own)]))


def test_readmitting_a_gyro_that_is_still_faulty_isolates_it_again() -> None:
    engine = FdiEngine(config())
    sim = run_sim(GEO, [Fault("gyro_5", "bias", 0.5, 40 * SIGMA)], seed=4, duration=3.0)
    feed(engine, sim.readings[:300])
    assert engine.excluded_ids == ["gyro_5"]
    engine.readmit(["gyro_5"])
    results = feed(engine, sim.readings[300:], start=300)
    isolated = [e.sensors for r in results for e in r.events if e.kind == "isolated"]
    assert isolated == [("gyro_5",)]
