"""Faults of every kind the field knows, in the engine: glitches are not failures, silent
sensors are excluded without parity, failures in sequence down to the last three gyros."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from helpers import SIGMA, T0_NS, config, events_of, feed, run_sim
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.sim.sensor_model import Fault, Motion

FAST = Motion("sinusoid", amplitude=(1.0, 0.8, 0.6), frequency=(0.5, 0.7, 0.3))


def _isolated(results):
    return [(t, s) for t, k, s in events_of(results) if k == "isolated"]


def test_a_single_spike_is_a_glitch_not_a_failure() -> None:
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, seed=1, duration=3.0)
    for burst in (1, 3):
        readings = sim.readings.copy()
        readings[300 : 300 + burst, 2] += 1e4 * SIGMA  # a 10 000 σ burst on gyro_3
        engine = FdiEngine(cfg)
        results = [engine.step_array(T0_NS + j * 5_000_000, m) for j, m in enumerate(readings)]
        assert _isolated(results) == [], (burst, events_of(results))
        assert engine.excluded == []
        assert "detected" in [k for _, k, _ in events_of(results)]  # it was seen
        for j in range(300, 300 + burst):  # and not passed on: no rate, or one without it
            r = results[j]
            if r.rate is not None:
                e = r.rate - sim.truth[j]
                assert e @ np.linalg.solve(r.rate_covariance, e) < stats.chi2.isf(1e-6, 3)
        assert results[-1].rate is not None and not results[-1].detected


def test_intermittent_spikes_are_isolated() -> None:
    cfg = config("dodecahedron6")
    faults = [Fault("gyro_4", "intermittent", 1.0, 200 * SIGMA, duty=0.1)]
    results = feed(FdiEngine(cfg), run_sim(cfg.geometry, faults, seed=2, duration=4.0))
    iso = _isolated(results)
    assert [s for _, s in iso] == [("gyro_4",)], events_of(results)
    assert iso[0][0] < 2.0


def test_noise_increase_is_isolated() -> None:
    cfg = config("cone5")
    faults = [Fault("gyro_2", "noise", 1.0, 8 * SIGMA)]
    results = feed(FdiEngine(cfg), run_sim(cfg.geometry, faults, seed=3, duration=5.0))
    assert [s for _, s in _isolated(results)] == [("gyro_2",)], events_of(results)


@pytest.mark.parametrize(("kind", "magnitude", "within"),
                         [("stuck", 0.0, 0.2), ("ramp", 400 * SIGMA, 0.5),
                          ("scale", 1e-4, 0.5)])
def test_stuck_ramp_and_scale_faults_under_motion(kind: str, magnitude: float,
                                                  within: float) -> None:
    cfg = config("dodecahedron6")
    faults = [Fault("gyro_5", kind, 1.0, magnitude)]
    results = feed(FdiEngine(cfg), run_sim(cfg.geometry, faults, seed=4, duration=3.0,
                                           motion=FAST))
    iso = _isolated(results)
    assert [s for _, s in iso] == [("gyro_5",)], events_of(results)
    assert 1.0 <= iso[0][0] <= 1.0 + within


def test_a_silent_sensor_is_excluded_without_parity_and_the_rate_goes_on() -> None:
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, seed=5, duration=2.0)
    readings = sim.readings.copy()
    readings[200:, 1] = np.nan  # gyro_2 dies at 1 s
    engine = FdiEngine(cfg)
    results = [engine.step_array(T0_NS + j * 5_000_000, m) for j, m in enumerate(readings)]
    iso = [(t, s) for t, k, s in events_of(results) if k == "isolated"]
    assert [s for _, s in iso] == [("gyro_2",)]
    assert 1.0 + 0.1 <= iso[0][0] <= 1.0 + 0.1 + 0.006  # missing_timeout, 0.1 s
    assert all(r.rate is not None for r in results)  # never a gap in the rate
    for j, r in enumerate(results[200:], start=200):
        e = r.rate - sim.truth[j]
        assert e @ np.linalg.solve(r.rate_covariance, e) < stats.chi2.isf(1e-6, 3)
    assert engine.mode == "single_isolation" and engine.missing["gyro_2"] >= 20


def test_sequential_failures_down_to_three_and_below() -> None:
    cfg = config("dodecahedron6")
    faults = [Fault("gyro_1", "bias", 1.0, 30 * SIGMA), Fault("gyro_2", "bias", 2.0, 30 * SIGMA)]
    sim = run_sim(cfg.geometry, faults, seed=6, duration=6.0)
    readings = sim.readings.copy()
    readings[600:, 2] = np.nan  # gyro_3 stops reporting at 3 s
    readings[1000:, 3] = np.inf  # gyro_4 reads infinity from 5 s
    engine = FdiEngine(cfg)
    results = [engine.step_array(T0_NS + j * 5_000_000, m) for j, m in enumerate(readings)]
    iso = _isolated(results)
    assert [s for _, s in iso] == [("gyro_1",), ("gyro_2",), ("gyro_3",), ("gyro_4",)]
    for (t, _), start in zip(iso, (1.0, 2.0, 3.0, 5.0), strict=True):
        assert start <= t <= start + 0.15
    modes = []
    for r in results:
        if not modes or modes[-1] != r.mode:
            modes.append(r.mode)
    assert modes == ["double_isolation", "single_isolation", "detection_only",
                     "no_redundancy", "no_rate"]
    three = [(j, r) for j, r in enumerate(results) if r.mode == "no_redundancy"]
    # gyro_4 silent before its exclusion leaves two reporting gyros: no rate, rightly
    assert all(r.rate is not None for j, r in three if j < 1000)
    three = [(j, r) for j, r in three if j < 1000]
    assert len(three) > 300
    nees = [(r.rate - sim.truth[j]) @ np.linalg.solve(r.rate_covariance, r.rate - sim.truth[j])
            for j, r in three]
    assert abs(np.mean(nees) - 3.0) < 4.5 * np.sqrt(6 / len(nees))  # the rate is still right
    assert all(r.rate is None for r in results if r.mode == "no_rate")


def test_a_jump_of_hours_in_the_stamps_starts_the_window_afresh() -> None:
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, [Fault("gyro_6", "bias", 0.5, 3 * SIGMA)], seed=7,
                  duration=1.0)
    engine = FdiEngine(cfg)
    for j, m in enumerate(sim.readings):
        engine.step_array(T0_NS + j * 5_000_000, m)
    assert engine.tests.window.count == cfg.detection.window
    later = T0_NS + 3 * 3600 * 10**9
    r = engine.step_array(later, sim.readings[0])
    assert not r.accepted  # held out: one far-ahead stamp is an outlier until confirmed
    r = engine.step_array(later + 5_000_000, sim.readings[1])
    # nothing from before the gap is left; the new epoch waits in the glitch gate
    assert r.accepted and engine.gaps == 1 and engine.tests.window.count == 0
