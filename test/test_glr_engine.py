"""The GLR detector in the engine (`detector: glr`): detection near Lorden's bound, the
right gyro isolated, its false alarms no more frequent than stated, glitches and still
starts with compensation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import SIGMA, T0_NS, config, run_sim
from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.sim.sensor_model import Fault

ONSET = 1.0  # s; 200 Hz


def _run(name: str, size: float, seed: int, **kw: object) -> tuple[int | None, int | None, tuple]:
    """(detection delay, isolation delay, isolated sensors) of a bias step of `size` σ on
    gyro_2, in samples after the onset."""
    cfg = config(name, detector="glr", **kw)
    engine = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, [Fault("gyro_2", "bias", ONSET, size * SIGMA)], seed=seed)
    onset = int(ONSET * 200)
    detected = isolated = None
    who: tuple = ()
    for j in range(sim.t.size):
        for ev in engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j]).events:
            if ev.kind == "detected" and detected is None:
                detected = j - onset
            if ev.kind == "isolated" and isolated is None:
                isolated, who = j - onset, ev.sensors
    return detected, isolated, who


@pytest.mark.parametrize(("name", "visibility"), [("dodecahedron6", 0.5), ("cone5", 0.4)])
@pytest.mark.parametrize("size", [2.0, 3.0, 6.0])
def test_glr_detects_within_1_25_of_lordens_bound_and_isolates_the_faulty_gyro(
        name: str, visibility: float, size: float) -> None:
    """Mean delay over 10 seeded runs ≤ 1.25 × ln(ARL₀)/KL + 1 (ARL₀ the stated 1e8; the
    measured one is longer, so the bound there is higher still); every run isolates gyro_2."""
    runs = [_run(name, size, seed) for seed in range(10)]
    assert all(d is not None and d >= 0 for d, _, _ in runs)
    assert all(who == ("gyro_2",) for _, _, who in runs)
    bound = math.log(1e8) / (size**2 * visibility / 2)
    mean = float(np.mean([d for d, _, _ in runs]))
    assert mean <= 1.25 * bound + 1, (mean, bound)


def test_glr_false_alarms_are_no_more_frequent_than_stated() -> None:
    """glr_arl0 = 300 epochs, where Monte Carlo can measure it: 40 healthy seeded runs of up
    to 6,000 epochs, the mean epochs to the first detection at least 300 (run lengths
    censored at 6,000 count as 6,000: the true mean is only longer)."""
    cfg = config("dodecahedron6", detector="glr", glr_arl0=300.0)
    lengths = []
    for seed in range(40):
        engine = FdiEngine(cfg)
        sim = run_sim(cfg.geometry, seed=100 + seed, duration=30.0)
        first = sim.t.size
        for j in range(sim.t.size):
            if engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j]).events:
                first = j
                break
        lengths.append(first)
    assert np.mean(lengths) >= 300
    assert np.median(lengths) < 6000  # it does alarm: the rate is measured, not censored


def test_glr_at_the_default_raises_nothing_on_a_healthy_run() -> None:
    cfg = config("cone5", detector="glr")
    engine = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, seed=7, duration=60.0)
    for j in range(sim.t.size):
        assert not engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j]).events


def test_a_glitch_is_excised_from_the_glr_and_isolates_nothing() -> None:
    """Two epochs of a 500 σ spike on one gyro: the snapshot test sees them at once (a
    detection), the glitch gate leaves them out, and the GLR forgets them, so nothing is
    excluded; a step of the same size that lasts is isolated."""
    cfg = config("dodecahedron6", detector="glr")
    g = cfg.geometry
    for duration, excluded in ((0.01, []), (None, ["gyro_4"])):
        end = None if duration is None else 1.0 + duration
        sim = run_sim(g, [Fault("gyro_4", "bias", 1.0, 500 * SIGMA, end=end)], seed=3)
        engine = FdiEngine(cfg)
        for j in range(sim.t.size):
            engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j])
        assert engine.excluded_ids == excluded


def test_glr_arl0_must_be_more_than_one_epoch() -> None:
    with pytest.raises(ConfigError, match="glr_arl0 is 0.5"):
        config("dodecahedron6", detector="glr", glr_arl0=0.5)
    assert config("dodecahedron6", detector="glr", glr_arl0=0).detection.glr_arl0 == 0


def test_glr_with_compensation_a_still_start_then_a_turn_raises_nothing() -> None:
    """The GLR's sums are widened by the largest compensation error of its horizon: a robot
    still at power-up that then turns (misalignment and scale factors unobservable until
    the turn) gives no alarm, and a 6 σ step after the turn is isolated."""
    from skewed_imu_fdi.core.geometry import dodecahedron6
    from skewed_imu_fdi.sim.sensor_model import Motion, SensorErrors, simulate

    sigma, mis, sf = 1e-4, 3e-3, 1e-3
    ids, H = dodecahedron6()
    cfg = FdiConfig.from_parameters({
        "sensor_ids": ids, "sensor_axes": H.ravel().tolist(), "noise_stddev": sigma,
        "misalignment_stddev": mis, "scale_factor_stddev": sf, "bias_stddev": 5 * sigma,
        "detector": "glr"})
    g = cfg.geometry
    for fault, want in (([], []), ([Fault("gyro_5", "bias", 8.0, 6 * sigma)], ["gyro_5"])):
        errors = SensorErrors.draw(g.n, np.random.default_rng([4, 1]), mis, sf, 5 * sigma)
        motion = Motion("sinusoid", amplitude=(0.3, 0.2, 0.1), frequency=(0.3, 0.5, 0.7),
                        phase=(0.0, 1.0, 2.0), start=3.0)
        sim = simulate(g, rate_hz=200.0, duration=10.0, noise_stddev=sigma, errors=errors,
                       motion=motion, faults=fault, rng=np.random.default_rng([4, 2]))
        engine = FdiEngine(cfg)
        kinds = []
        for t, m in zip(sim.t, sim.readings, strict=True):
            res = engine.step_array(T0_NS + int(round(t * 1e9)), m)
            kinds += [(round(t, 3), ev.kind) for ev in res.events]
        assert engine.excluded_ids == want, kinds
        if not fault:
            assert kinds == []


def test_fdi_statistics_and_diagnostics_show_the_glr_statistic() -> None:
    """fdi/statistics' tests status carries the GLR statistic, threshold and change lag,
    the hypotheses' statistics are those on the mean since that change (the window of k
    epochs), and the array diagnostics' detection statistic is the GLR's."""
    from skewed_imu_fdi.outputs.fdi_outputs import statistics_statuses
    from skewed_imu_fdi.outputs.reporting import diagnostic_statuses

    cfg = config("dodecahedron6", detector="glr")
    engine = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, [Fault("gyro_2", "bias", ONSET, 4 * SIGMA)], seed=2)
    seen_alarm = False
    for j in range(sim.t.size):
        res = engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j])
        if j < 50:
            continue
        G, h, k = res.glr
        values = dict(statistics_statuses(cfg, "fdi_node", res)[0].values)
        assert float(values["glr statistic"]) == pytest.approx(G, rel=1e-8)
        assert float(values["glr threshold"]) == pytest.approx(h, rel=1e-8)
        assert int(values["glr change lag"]) == k
        array = dict(diagnostic_statuses(engine.status(), cfg, "fdi_node")[-1].values)
        assert float(array["detection statistic"]) == pytest.approx(G, rel=1e-5)
        if h < G and not seen_alarm:
            seen_alarm = True
            onset = int(ONSET * 200)
            assert abs((j - k + 1) - onset) <= 5  # the change lag points at the onset
    assert seen_alarm


def test_glr_with_four_gyros_detects_and_says_ambiguous() -> None:
    """Four gyros: one parity direction, every sensor's the same; a fault is detected and
    reported ambiguous, nothing is excluded, and no rate goes out while it lasts."""
    from skewed_imu_fdi.core.geometry import dodecahedron6

    ids, H = dodecahedron6()
    for n, kinds in ((4, ["detected", "ambiguous"]),):
        cfg = FdiConfig.from_parameters({"sensor_ids": ids[:n], "sensor_axes":
                                         H[:n].ravel().tolist(), "noise_stddev": SIGMA,
                                         "detector": "glr"})
        engine = FdiEngine(cfg)
        sim = run_sim(cfg.geometry, [Fault("gyro_2", "bias", ONSET, 10 * SIGMA)], seed=9)
        got = []
        for j in range(sim.t.size):
            res = engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j])
            got += [ev.kind for ev in res.events]
            if n == 4 and res.detected:
                assert res.rate is None
        assert got == kinds and engine.excluded_ids == []


def test_glr_starts_afresh_after_a_gap_in_the_stamps() -> None:
    """Data from before a gap longer than max_gap says nothing about now: the GLR's sums
    are cleared, so a bias that was there before the gap is not compared with after it."""
    cfg = config("dodecahedron6", detector="glr")
    engine = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, seed=4)
    for j in range(300):
        engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j])
    assert engine.tests.glr.detector.count == 300
    later = T0_NS + 10**10  # 10 s later: a gap (max_gap 1 s); the next epoch confirms it
    engine.step_array(later, sim.readings[300])
    engine.step_array(later + 5_000_000, sim.readings[301])
    assert engine.gaps == 1 and engine.tests.glr.detector.count == 1


@pytest.mark.parametrize(("faults", "scale"), [
    ((("gyro_1", 20.0),), 1.0), ((("gyro_1", 20.0),), 0.25),  # the paper's (d) and smaller
    ((("gyro_1", 40.0), ("gyro_4", 32.0)), 1.0),  # the paper's (e): two faults at once
    # not at a quarter of (e)'s sizes: there MVT and GLR alike name a wrong single gyro
    # first in 4 of 10 runs (the pair's parity then lies close to a third gyro's column)
])
def test_glr_isolates_the_papers_d_and_e_right_or_says_ambiguous(
        faults: tuple[tuple[str, float], ...], scale: float) -> None:
    """Experiments (d) and (e) of the paper with glr, 10 seeded runs each: the first
    isolation names exactly the faulty gyros, or the fault is reported ambiguous; a
    healthy gyro is never excluded."""
    faulty = tuple(sorted(s for s, _ in faults))
    for seed in range(10):
        cfg = config("dodecahedron6", detector="glr")
        engine = FdiEngine(cfg)
        sim = run_sim(cfg.geometry, [Fault(s, "bias", ONSET, scale * size * SIGMA)
                                     for s, size in faults], seed=40 + seed)
        first = None
        for j in range(sim.t.size):
            res = engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j])
            for ev in res.events:
                if ev.kind in ("isolated", "ambiguous") and first is None:
                    first = (ev.kind, ev.sensors)
        assert first is not None, seed
        if first[0] == "isolated":
            assert first[1] == faulty, (seed, first)
        assert set(engine.excluded_ids) <= set(faulty), (seed, engine.excluded_ids)
