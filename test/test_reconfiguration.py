"""Reconfiguration (core/reconfiguration.py): the rate from the sensors at hand and the
redundancy modes."""

from __future__ import annotations

import numpy as np
import pytest

from skewed_imu_fdi.core.geometry import dodecahedron6
from skewed_imu_fdi.core.reconfiguration import (
    MODES,
    LeastSquaresRate,
    rate_through,
    redundancy_mode,
)


def test_the_modes_by_healthy_count() -> None:
    got = [redundancy_mode(n) for n in (8, 6, 5, 4, 3, 2, 0)]
    assert got == ["double_isolation", "double_isolation", "single_isolation",
                   "detection_only", "no_redundancy", "no_rate", "no_rate"]
    assert set(got) == set(MODES)


@pytest.mark.parametrize("rows", [[0, 1, 2], [0, 2, 3, 5], list(range(6))])
def test_rate_through_is_least_squares_with_its_covariance(rows: list[int]) -> None:
    rng = np.random.default_rng(9)
    _, H = dodecahedron6()
    A = H[rows]
    w = np.array([0.3, -1.2, 2.0])
    y = A @ w + rng.normal(scale=1e-3, size=len(rows))
    rate, cov, gain = rate_through(A, y, 1e-3)
    np.testing.assert_allclose(rate, np.linalg.lstsq(A, y, rcond=None)[0], atol=1e-12)
    np.testing.assert_allclose(cov, 1e-6 * np.linalg.inv(A.T @ A), rtol=1e-12)
    np.testing.assert_allclose(gain @ A, np.eye(3), atol=1e-12)
    full = LeastSquaresRate(A, 1e-3)
    np.testing.assert_allclose(full.gain @ y, rate, atol=1e-12)


def test_axes_that_do_not_span_the_space_give_no_rate() -> None:
    A = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0], [1.0, -1.0, 1e-9]])
    assert rate_through(A, np.zeros(4), 1e-3) is None
    assert rate_through(np.full((3, 3), np.nan), np.zeros(3), 1e-3) is None
    assert not LeastSquaresRate(A[:3], 1e-3).available
