"""Decision tests: false-alarm rates match their configured probability; thresholds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from helpers import SIGMA, T0_NS, config, run_sim
from skewed_imu_fdi.core.decision import HypothesisBank, decide_epoch, hypothesis_name
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.core.geometry import dodecahedron6
from skewed_imu_fdi.sim.sensor_model import Motion


@pytest.mark.parametrize("name", ["dodecahedron6", "cone5"])
@pytest.mark.parametrize("detector", ["mvt", "glt"])
def test_false_alarm_rate_of_every_test_matches_its_probability(name: str, detector: str) -> None:
    """Healthy data, α = 0.05 split between the window test and the snapshot test: each
    hypothesis' statistic exceeds its threshold on α/2 of independent epochs (one per window),
    within a binomial tolerance of 4.5 sigma, and the detector fires on at most α of them."""
    alpha, k = 0.05, 8
    # the glitch gate leaves alarming bursts out of the window: off, so the window keeps
    # its plain χ² law at this large α
    cfg = config(name, detector=detector, window=k, false_alarm_probability=alpha,
                 confirm_epochs=10**5, ambiguity_epochs=10**6, glitch_samples=0)
    engine = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, seed=11, duration=120.0, rate_hz=200.0)
    n_h = len(engine.bank.hypotheses)
    exceed_window, exceed_snapshot = np.zeros(n_h), np.zeros(n_h)
    detections = trials = 0
    for j in range(sim.t.size):
        res = engine.step_array(T0_NS + j * 5_000_000, sim.readings[j])
        if j >= k and (j + 1) % k == 0:  # disjoint windows: independent samples
            thr = engine.bank.thresholds
            exceed_window += res.statistics > thr
            exceed_snapshot += res.snapshot_statistics > thr
            detections += res.decision.detected
            trials += 1
    assert engine.excluded == []  # nothing isolated: the bank is the same throughout
    p = alpha / 2
    tol = 4.5 * np.sqrt(trials * p * (1 - p))
    testable = engine.bank.dof > 0  # a hypothesis with no parity relation left cannot reject
    assert testable.sum() == (22 if name == "dodecahedron6" else 6)
    for exceed in (exceed_window, exceed_snapshot):
        counts = dict(zip(names(engine), exceed.astype(int).tolist(), strict=True))
        assert np.all(np.abs(exceed[testable] - p * trials) < tol), (trials, counts)
        assert np.all(exceed[~testable] == 0)
    assert p * trials - tol < detections < alpha * trials + tol


def names(engine: FdiEngine) -> list[str]:
    return [hypothesis_name(engine.sensor_ids, h) for h in engine.bank.hypotheses]


def test_thresholds_come_from_the_chi_square_quantiles() -> None:
    cfg = config("dodecahedron6")
    bank = FdiEngine(cfg).bank
    # 1e-8 per epoch, half to the window test and half to the snapshot test
    assert bank.thresholds[0] == pytest.approx(stats.chi2.isf(0.5e-8, 3))
    sizes = bank.sizes
    assert np.allclose(bank.thresholds[sizes == 1], stats.chi2.isf(0.5e-8, 2))
    assert np.allclose(bank.thresholds[sizes == 2], stats.chi2.isf(0.5e-8, 1))
    plain = FdiEngine(config("dodecahedron6", snapshot_test=False)).bank
    assert plain.thresholds[0] == pytest.approx(stats.chi2.isf(1e-8, 3))
    assert len(bank.hypotheses) == 1 + 6 + 15


def test_defaults_raise_no_false_alarm_in_half_an_hour_at_200_hz() -> None:
    """Default α = 1e-8 per epoch: 360 000 healthy epochs expect 0.0036 alarms (union bound)."""
    cfg = config("dodecahedron6")
    engine = FdiEngine(cfg)
    epochs = 0
    for chunk in range(6):
        sim = run_sim(cfg.geometry, seed=100 + chunk, duration=300.0,
                      motion=Motion("sinusoid", amplitude=(1.0, 0.5, 0.2),
                                    frequency=(0.3, 0.5, 0.7)))
        for j in range(sim.t.size):
            res = engine.step_array(T0_NS + (epochs + j) * 5_000_000, sim.readings[j])
            assert not res.events, res.events
        epochs += sim.t.size
    assert epochs == 360_000
    assert engine.events == []


def test_statistic_is_the_windowed_mean_of_eq_10() -> None:
    """T_all equals k‖V r̄‖²/σ² computed by hand from the last k readings."""
    k, g = 20, 3
    cfg = config("cone5", window=k, glitch_samples=g)
    engine = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, seed=3, duration=1.0)
    for j in range(sim.t.size):
        res = engine.step_array(T0_NS + j * 5_000_000, sim.readings[j])
    # the window lags the glitch gate's g epochs
    rbar = sim.readings[-k - g : -g].mean(axis=0)
    p = engine.bank.V @ rbar
    assert res.statistics[0] == pytest.approx(k * p @ p / SIGMA**2, rel=1e-7)


@pytest.mark.parametrize("n", [4, 5, 16])
def test_segment_sums_of_a_large_bank_are_the_indicator_products(
    n: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Both ways of summing each hypothesis' squared parity values agree to rounding: the
    indicator product (small banks) and np.add.reduceat (over SEGMENT_SUMS_ROWS rows),
    with hypotheses of no parity relation left (4 and 5 gyros) at 0 either way."""
    import skewed_imu_fdi.core.parity as parity

    rng = np.random.default_rng([11, n])
    H = rng.normal(size=(n, 3))
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    monkeypatch.setattr(parity, "SEGMENT_SUMS_ROWS", 0)  # every bank takes segment sums
    kw = {"max_faults": 2, "false_alarm_probability": 1e-3, "isolation_probability": 1e-3}
    bank = HypothesisBank(H, tuple(range(n)), **kw)
    assert bank._sums.reduce and (n == 16 or not bank.dof.all())
    for _ in range(50):
        z = rng.normal(size=bank.n_rows)
        k, lam = int(rng.integers(1, 400)), float(rng.uniform(0, 1e-2))
        want = bank._sums.matrix @ (z * z) * (k / (SIGMA * SIGMA * (1.0 + k * lam)))
        got = bank.statistics(z, k, SIGMA, lam)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0)
        assert np.all(got[bank.dof == 0] == 0.0)
    monkeypatch.undo()
    assert HypothesisBank(H, tuple(range(n)), **kw)._sums.reduce == (n == 16)


def _bank6() -> HypothesisBank:
    _, H = dodecahedron6()
    return HypothesisBank(H, tuple(range(6)), max_faults=1, false_alarm_probability=1e-3,
                          isolation_probability=1e-3)


def _stats(bank: HypothesisBank, fault_on: int | None, scale: float) -> np.ndarray:
    """Statistics that reject every hypothesis but 'without fault_on' (None: all quiet)."""
    T = bank.thresholds * scale
    if fault_on is not None:
        T = bank.thresholds * 10.0
        T[bank.hypotheses.index((fault_on,))] = 0.0
    return T


def test_decide_epoch_the_window_isolates_and_the_snapshot_adds_rejections() -> None:
    bank = _bank6()
    z = np.zeros(bank.n_rows)
    quiet = _stats(bank, None, 0.1)
    ed = decide_epoch(bank, "mvt", window=_stats(bank, 2, 1), snapshot=quiet, z_mean=z, z=z,
                      k=10, sigma=SIGMA, windowed=True, snapshot_test=True)
    assert ed.decision.isolated == (2,) and ed.window_alarm and ed.spike is None
    # the snapshot's rejections count with snapshot_test: 'without 2' rejects there too
    snap = quiet.copy()
    snap[bank.hypotheses.index((2,))] = bank.thresholds[0] * 10
    ed = decide_epoch(bank, "mvt", window=_stats(bank, 2, 1), snapshot=snap, z_mean=z, z=z,
                      k=10, sigma=SIGMA, windowed=True, snapshot_test=True)
    assert ed.decision.detected and ed.decision.isolated is None
    ed = decide_epoch(bank, "mvt", window=_stats(bank, 2, 1), snapshot=snap, z_mean=z, z=z,
                      k=10, sigma=SIGMA, windowed=True, snapshot_test=False)
    assert ed.decision.isolated == (2,)


def test_decide_epoch_an_epoch_alone_alarming_is_a_spike_for_mvt_only() -> None:
    bank = _bank6()
    z = np.zeros(bank.n_rows)
    quiet = _stats(bank, None, 0.1)
    ed = decide_epoch(bank, "mvt", window=quiet, snapshot=_stats(bank, 4, 1), z_mean=z, z=z,
                      k=10, sigma=SIGMA, windowed=True, snapshot_test=True)
    assert not ed.window_alarm and ed.spike is not None and ed.spike.isolated == (4,)
    assert ed.decision.isolated == (4,)  # and the decision sees it (confirmed longer)
    ed = decide_epoch(bank, "glt", window=quiet, snapshot=_stats(bank, 4, 1), z_mean=z, z=z,
                      k=10, sigma=SIGMA, windowed=True, snapshot_test=True)
    assert ed.spike is None and ed.dfi is not None and ed.dfi.shape == (6,)


def test_decide_epoch_while_calibrating_only_the_snapshot_counts() -> None:
    bank = _bank6()
    z = np.zeros(bank.n_rows)
    quiet = _stats(bank, None, 0.1)
    ed = decide_epoch(bank, "mvt", window=_stats(bank, 1, 1), snapshot=quiet, z_mean=z, z=z,
                      k=10, sigma=SIGMA, windowed=False, snapshot_test=False)
    assert not ed.decision.detected and not ed.window_alarm


def test_decide_epoch_glt_takes_its_dfi_from_the_window_when_it_alarms() -> None:
    bank = _bank6()
    rng = np.random.default_rng(5)
    z_mean, z = rng.normal(size=bank.n_rows), rng.normal(size=bank.n_rows)
    alarm, quiet = _stats(bank, 0, 1), _stats(bank, None, 0.1)
    ed = decide_epoch(bank, "glt", window=alarm, snapshot=quiet, z_mean=z_mean, z=z, k=10,
                      sigma=SIGMA, windowed=True, snapshot_test=True)
    np.testing.assert_array_equal(ed.dfi, bank.glt_dfi(z_mean, 10, SIGMA))
    ed = decide_epoch(bank, "glt", window=quiet, snapshot=alarm, z_mean=z_mean, z=z, k=10,
                      sigma=SIGMA, windowed=True, snapshot_test=True)
    np.testing.assert_array_equal(ed.dfi, bank.glt_dfi(z, 1, SIGMA))


@pytest.mark.parametrize("n", [6, 16])
def test_statistics_many_is_statistics_per_row(n: int) -> None:
    """Both ways of summing (the indicator product, segment sums for a large bank)."""
    rng = np.random.default_rng(n)
    if n == 6:
        _, H = dodecahedron6()
    else:
        H = rng.normal(size=(n, 3))
        H /= np.linalg.norm(H, axis=1, keepdims=True)
    bank = HypothesisBank(H, tuple(range(n)), max_faults=2, false_alarm_probability=1e-6,
                          isolation_probability=1e-6)
    Z = rng.normal(size=(7, bank.n_rows))
    k, unc = np.arange(1, 8), np.linspace(0.0, 0.3, 7)
    got = bank.statistics_many(Z, k, SIGMA, unc)
    det = bank.detection_statistics_many(Z[:, : int(bank.dof[0])], k, SIGMA, unc)
    for i in range(7):
        want = bank.statistics(Z[i], int(k[i]), SIGMA, float(unc[i]))
        assert np.allclose(got[i], want, rtol=1e-12, atol=0.0)
        assert det[i] == pytest.approx(want[0], rel=1e-12)
