"""The noise σ measured from the parity residual (core/noise.py), against noise_stddev."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import SIGMA, T0_NS, config, run_sim
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.core.noise import NoiseMonitor
from skewed_imu_fdi.outputs.reporting import WARN, diagnostic_statuses


def _feed(mon: NoiseMonitor, p: np.ndarray, episode: np.ndarray | None = None) -> None:
    for j, row in enumerate(p):
        mon.push(row, 0.0, bool(episode[j]) if episode is not None else False)


@pytest.mark.parametrize("rows", [1, 3, 13])
def test_white_parity_measures_its_sigma(rows: int) -> None:
    rng = np.random.default_rng(rows)
    mon = NoiseMonitor(1e-4)
    _feed(mon, rng.normal(0.0, 1e-4, (4000, rows)))
    assert mon.measured == pytest.approx(1e-4, rel=0.05)
    assert mon.warning is None and not mon.mismatch


def test_nothing_is_measured_before_three_blocks() -> None:
    mon = NoiseMonitor(1.0, block=100)
    _feed(mon, np.random.default_rng(0).normal(size=(299, 3)))
    assert mon.measured is None
    _feed(mon, np.random.default_rng(1).normal(size=(1, 3)))
    assert mon.measured is not None


@pytest.mark.parametrize("fault", ["step", "ramp", "spikes"])
def test_a_fault_does_not_inflate_the_estimate(fault: str) -> None:
    """Detrended blocks and a median over blocks: a bias step, a drift and a few spike
    bursts leave the measured σ within 5 % of the truth."""
    rng = np.random.default_rng(7)
    p = rng.normal(0.0, 1.0, (10000, 3))
    t = np.arange(10000)
    if fault == "step":
        p[5000:, 0] += 30.0
    elif fault == "ramp":
        p[:, 1] += 0.01 * t  # 100 sigma over the run
    else:
        for start in (1000, 4000, 7000):
            p[start:start + 20, 2] += 1e3
    mon = NoiseMonitor(1.0)
    _feed(mon, p)
    assert mon.measured == pytest.approx(1.0, rel=0.05)


def test_blocks_of_an_isolated_fault_are_dropped() -> None:
    """Blocks that end during a detection are held back: dropped when it ends in an
    isolation, so even extra noise on the faulty gyro (which detrending cannot remove)
    leaves the estimate alone."""
    rng = np.random.default_rng(3)
    p = rng.normal(0.0, 1.0, (6000, 3))
    p[3000:3600] *= 10.0  # a noise fault until its isolation at 3600
    episode = np.zeros(6000, dtype=bool)
    episode[3000:3600] = True
    mon = NoiseMonitor(1.0)
    for j in range(6000):
        mon.push(p[j], 0.0, bool(episode[j]))
        if j == 3599:
            mon.episode_isolated()
    assert mon.measured == pytest.approx(1.0, rel=0.05)


def test_uncalibrated_epochs_do_not_count() -> None:
    mon = NoiseMonitor(1.0, max_uncertainty=0.1)
    for row in np.random.default_rng(0).normal(0.0, 5.0, (2000, 3)):
        mon.push(row, 0.5, False)  # compensation error not small against the noise
    assert mon.measured is None


@pytest.mark.parametrize(("real", "warns"), [(1.0, False), (1.3, False), (2.0, True),
                                             (0.5, True)])
def test_the_warning_says_the_measured_value_once(real: float, warns: bool) -> None:
    mon = NoiseMonitor(1e-4)
    _feed(mon, np.random.default_rng(1).normal(0.0, real * 1e-4, (3000, 3)))
    assert (mon.warning is not None) is warns
    if warns:
        first = mon.warning
        said = float(first.split()[2])  # 'measured noise X rad/s is ...'
        assert said == pytest.approx(real * 1e-4, rel=0.1) and "noise_stddev" in first
        _feed(mon, np.random.default_rng(2).normal(0.0, 3 * real * 1e-4, (3000, 3)))
        assert mon.warning == first  # set once, then kept


def test_engine_reports_the_real_noise_when_the_datasheet_is_off() -> None:
    """The data have twice the stated noise: the engine measures the real σ, says so once
    in the summary diagnostic (WARN with the measured value) and in its summary."""
    cfg = config("dodecahedron6", noise_stddev=SIGMA)
    # 15 s: an episode that never isolates counts its blocks after 12 of them (2400 epochs)
    sim = run_sim(cfg.geometry, seed=4, duration=15.0, sigma=2 * SIGMA)
    engine = FdiEngine(cfg)
    for j, m in enumerate(sim.readings):
        engine.step_array(T0_NS + j * 5_000_000, m)
    assert engine.noise.measured == pytest.approx(2 * SIGMA, rel=0.1)
    summary = engine.summary()
    assert summary["measured_noise_stddev"] == engine.noise.measured
    assert float(summary["noise_warning"].split()[2]) == pytest.approx(2 * SIGMA, rel=0.1)
    status = diagnostic_statuses(engine.status(), engine.config, "fdi_node")[-1]
    values = dict(status.values)
    assert status.level >= WARN and engine.noise.text() in status.message
    assert float(values["noise measured from parity"]) == pytest.approx(2 * SIGMA, rel=0.1)
    assert float(values["noise_stddev (stated)"]) == pytest.approx(SIGMA, rel=1e-5)


def test_engine_noise_estimate_ignores_an_isolated_bias_fault() -> None:
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, seed=5, duration=12.0)
    readings = sim.readings.copy()
    readings[1000:, 2] += 30 * SIGMA  # a 30 sigma bias step on gyro_3 at 5 s
    engine = FdiEngine(cfg)
    for j, m in enumerate(readings):
        engine.step_array(T0_NS + j * 5_000_000, m)
    assert engine.excluded_ids == ["gyro_3"]
    assert engine.noise.measured == pytest.approx(SIGMA, rel=0.08)
    assert engine.noise.warning is None
    status = diagnostic_statuses(engine.status(), engine.config, "fdi_node")[-1]
    assert "measured noise" not in status.message


def test_push_many_is_pushes_one_by_one() -> None:
    rng = np.random.default_rng(8)
    P = rng.normal(scale=SIGMA, size=(1234, 3))
    seq, bulk = NoiseMonitor(SIGMA), NoiseMonitor(SIGMA)
    for p in P:
        seq.push(p, 0.0, False)
    bulk.push_many(P[:100], False)
    bulk.push_many(P[100:], False)
    assert seq.measured is not None and bulk.measured == pytest.approx(seq.measured,
                                                                       rel=1e-12)
    assert bulk._count == seq._count
