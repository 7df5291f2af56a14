"""The GLR detector's core (core/glr.py): the lag grid, the exceedance probability and the
threshold against Monte Carlo, the statistic against a brute force over every change time,
excision and reprojection."""

from __future__ import annotations

import numpy as np
import pytest

from skewed_imu_fdi.core.decision import HypothesisBank
from skewed_imu_fdi.core.geometry import dodecahedron6
from skewed_imu_fdi.core.glr import DENSE_LAGS, GlrDetector, exceedance, lag_grid, threshold


def test_the_lag_grid_is_dense_then_at_most_1_32_apart() -> None:
    for window in (1, 10, 64, 65, 100, 400, 1000):
        lags = lag_grid(window)
        assert lags[0] == 1 and lags[-1] == window and np.all(np.diff(lags) > 0)
        dense = min(window, DENSE_LAGS)
        assert list(lags[:dense]) == list(range(1, dense + 1))
        sparse = lags[dense - 1:]
        assert np.all(np.diff(sparse) / sparse[1:] <= 1 / 32 + 1e-12)


@pytest.mark.parametrize("h", [3.0, 5.0])
def test_the_exceedance_matches_monte_carlo(h: float) -> None:
    """q(h) = P(max_k S_k²/(2k) > h) over the grid lags, against 100,000 seeded walks
    (within 4 standard errors)."""
    rng = np.random.default_rng(12)
    window = 150
    lags = lag_grid(window)
    S = np.cumsum(rng.normal(size=(100_000, window)), axis=1)[:, lags - 1]
    mc = float(np.mean((S**2 / (2 * lags)).max(axis=1) > h))
    q = exceedance(h, lags)
    se = np.sqrt(mc * (1 - mc) / S.shape[0])
    assert abs(q - mc) < 4 * se, (q, mc, se)


def test_the_threshold_gives_the_stated_per_epoch_exceedance() -> None:
    lags = lag_grid(300)
    for arl0, n in ((1e4, 6), (1e8, 6), (1e6, 1)):
        h = threshold(arl0, n, lags)
        assert n * exceedance(h, lags) * arl0 == pytest.approx(1.0, rel=3e-3)
    assert threshold(1e8, 6, lags) > threshold(1e4, 6, lags) > threshold(1e4, 1, lags)
    with pytest.raises(ValueError, match="arl0 must exceed"):
        threshold(1.0, 6, lags)


def _detector(window: int = 120) -> tuple[GlrDetector, HypothesisBank]:
    _, H = dodecahedron6()
    bank = HypothesisBank(H, tuple(range(6)), max_faults=1, false_alarm_probability=1e-6,
                          isolation_probability=1e-6)
    det = GlrDetector(6, window)
    det.design(bank.effective, int(bank.dof[0]), list(range(6)), 20.0)
    return det, bank


def test_the_statistic_is_the_brute_force_max_over_grid_lags_and_sensors() -> None:
    rng = np.random.default_rng(13)
    det, bank = _detector()
    sigma, lam = 2e-3, 0.01
    readings = rng.normal(scale=sigma, size=(300, 6))
    readings[250:, 3] += 3 * sigma  # a bias step on sensor 3
    E = bank.effective[: int(bank.dof[0])]
    U = E / np.linalg.norm(E, axis=0)
    for t, m in enumerate(readings):
        det.push(m, bank.effective @ m)
        G, k, j = det.statistic(sigma, lam)
        held = readings[max(0, t + 1 - det.window): t + 1]
        best = (0.0, 0, -1)
        for lag in det.lags[det.lags <= len(held)]:
            s = U.T @ (E @ held[-lag:].sum(axis=0))
            g = s**2 / (2 * sigma**2 * lag * (1 + lag * lam))
            if g.max() > best[0]:
                best = (float(g.max()), int(lag), int(np.argmax(g)))
        assert pytest.approx(best[0], rel=1e-9) == G and (k, j) == best[1:]
    assert j == 3 and 40 <= k <= 60  # the step is found with its change time
    np.testing.assert_allclose(det.mean(k), bank.effective @ readings[-k:].mean(axis=0),
                               atol=1e-15)


def test_an_excised_epoch_is_as_if_it_had_read_nothing() -> None:
    rng = np.random.default_rng(14)
    det, bank = _detector()
    ref, _ = _detector()
    readings = rng.normal(size=(40, 6))
    for t, m in enumerate(readings):
        det.push(m, bank.effective @ m)
        ref.push(m if t != 35 else np.zeros(6), bank.effective @ (m if t != 35 else 0 * m))
    det.excise(4)
    for k in (1, 4, 5, 6, 30, 40):
        np.testing.assert_allclose(det.mean(k), ref.mean(k), atol=1e-12)
    assert det.statistic(1.0, 0.0) == pytest.approx(ref.statistic(1.0, 0.0))


def test_reproject_recomputes_the_sums_with_a_new_design_and_offset() -> None:
    rng = np.random.default_rng(15)
    det, bank = _detector(window=50)
    readings = rng.normal(size=(130, 6))  # more than the window: the ring has wrapped
    for m in readings:
        det.push(m, np.full(bank.n_rows, 7.0))  # values of an old design
    offset = rng.normal(size=6)
    det.design(bank.effective, int(bank.dof[0]), list(range(6)), 20.0, offset)
    for k in (1, 17, 50):
        want = bank.effective @ (readings[-k:] - offset).mean(axis=0)
        np.testing.assert_allclose(det.mean(k), want, atol=1e-12)
    det.clear()
    assert det.statistic(1.0, 0.0) == (0.0, 0, -1)
