"""The compensation error's terms (core/compensation_error.py) against the covariances
they factor, computed directly from the filter's covariance and Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

from skewed_imu_fdi.core.compensation import CompensationFilter
from skewed_imu_fdi.core.compensation_error import CompensationError
from skewed_imu_fdi.core.geometry import dodecahedron6

SIGMA = 1e-3


def _filter(active: tuple[int, ...], updates: int = 30, seed: int = 4,
            bias_stddev: float = 1e-2, walk: float = 1e-5) -> CompensationFilter:
    """A filter a few updates in, on readings of a turning array (seeded)."""
    rng = np.random.default_rng(seed)
    _, H = dodecahedron6()
    flt = CompensationFilter(H, noise_stddev=SIGMA, misalignment_stddev=1e-3,
                             scale_factor_stddev=1e-3, bias_stddev=bias_stddev,
                             rate_process_noise=1.0, bias_random_walk=walk)
    for j in range(updates):
        w = np.array([np.sin(j / 5), np.cos(j / 7), 0.3])
        m = H @ w + 0.004 + rng.normal(scale=SIGMA, size=6)
        flt.predict(10**6 * (j + 1))
        flt.update(flt.linearise(m, active), freeze_errors=False, excluded=())
    return flt


def _parity_direct(flt: CompensationFilter, lin: object, w: np.ndarray) -> float:
    Jw = flt.error_jacobian(lin.active, w)
    C = lin.W @ Jw @ flt.P[3:, 3:] @ Jw.T @ lin.W.T / SIGMA**2
    return float(np.linalg.eigvalsh(C)[-1])


@pytest.mark.parametrize("active", [tuple(range(6)), (0, 1, 2, 4, 5)])
def test_the_parity_uncertainty_is_lambda_max_at_the_epochs_rate(active: tuple[int, ...]) -> None:
    flt = _filter(active)
    lin = flt.linearise(np.zeros(6), active)
    err = CompensationError(flt, SIGMA)
    err.refresh(lin)
    assert err.active == active
    for w in (np.zeros(3), np.array([0.3, -0.2, 0.1]), np.array([2.0, 1.0, -0.5])):
        exact = _parity_direct(flt, lin, w)
        # a large k solves for λ_max; the cached bound never undercuts it
        got = err.parity_uncertainty(w, 10**6, 0)
        assert got == pytest.approx(exact, rel=1e-7)  # the Cholesky's jitter
        near = w + 1e-9
        bound = err.parity_uncertainty(near, 10**6, 0)
        assert exact * (1 - 1e-7) <= bound <= exact * 1.1


def test_a_small_window_uses_the_trace_which_bounds_lambda() -> None:
    active = tuple(range(6))
    flt = _filter(active, updates=200, bias_stddev=1e-4, walk=0.0)
    lin = flt.linearise(np.zeros(6), active)
    err = CompensationError(flt, SIGMA)
    err.refresh(lin)
    w = np.array([0.1, 0.0, 0.0])
    exact = _parity_direct(flt, lin, w)
    got = err.parity_uncertainty(w, 1, 1)
    assert got < 0.02  # the trace branch
    assert exact * (1 - 1e-7) <= got
    assert err.parity_uncertainty(w, 10**6, 2) == pytest.approx(exact, rel=1e-7)


def test_the_rate_covariance_is_noise_plus_what_the_error_states_add() -> None:
    active = tuple(range(6))
    flt = _filter(active)
    lin = flt.linearise(np.zeros(6), active)
    err = CompensationError(flt, SIGMA)
    err.refresh(lin)
    for w in (np.zeros(3), np.array([1.0, -2.0, 0.5])):
        GPhi = lin.A_pinv @ flt.error_jacobian(active, w)
        want = SIGMA**2 * lin.AtA_inv + GPhi @ err.error_covariance(active) @ GPhi.T
        np.testing.assert_allclose(err.rate_covariance(w), want, rtol=1e-9, atol=1e-18)


def test_three_sensors_have_no_parity_and_no_widening() -> None:
    active = (0, 1, 2)
    flt = _filter(tuple(range(6)))
    err = CompensationError(flt, SIGMA)
    err.refresh(flt.linearise(np.zeros(6), active))
    assert err.parity_factor is None
    assert err.parity_uncertainty(np.ones(3), 100, 0) == 0.0
    assert np.all(np.linalg.eigvalsh(err.rate_covariance(np.ones(3))) > 0)


@pytest.mark.parametrize("k", [1, 50, 10**6])
def test_parity_uncertainty_many_is_the_sequence_of_calls(k: int) -> None:
    """In bulk, λ of each rate as the calls one after the other give it (to rounding), the
    cache left as those calls leave it, and as the first `rows` of them leave it."""
    active = tuple(range(6))
    flt = _filter(active)
    lin = flt.linearise(np.zeros(6), active)
    seq, bulk = CompensationError(flt, SIGMA), CompensationError(flt, SIGMA)
    seq.refresh(lin)
    bulk.refresh(lin)
    rng = np.random.default_rng(11)
    # a slow turn (the cache holds) with jumps (it does not)
    W = np.cumsum(rng.normal(scale=1e-3, size=(400, 3)), axis=0)
    W[150:] += 0.5
    W[300:] -= 1.0
    want = [seq.parity_uncertainty(w, k, 0) for w in W]
    before = bulk.cache(0)
    got, calls = bulk.parity_uncertainty_many(W, k, 0)
    assert np.allclose(got, want, rtol=1e-12, atol=0.0)
    assert 1 <= len(calls) < len(W)  # solved where the cache does not hold, only there
    assert bulk.cache(0)[2] == pytest.approx(seq.cache(0)[2], rel=1e-12)
    # as if only the first 200 had been asked for
    part = CompensationError(flt, SIGMA)
    part.refresh(lin)
    for w in W[:200]:
        part.parity_uncertainty(w, k, 0)
    bulk.restore_cache(0, before, calls, 200)
    assert np.array_equal(bulk.cache(0)[1], part.cache(0)[1])
    assert bulk.parity_uncertainty(W[200], k, 0) == pytest.approx(
        part.parity_uncertainty(W[200], k, 0), rel=1e-12)


def test_rate_covariance_many_is_each_rate_covariance() -> None:
    active = tuple(range(6))
    flt = _filter(active)
    err = CompensationError(flt, SIGMA)
    err.refresh(flt.linearise(np.zeros(6), active))
    W = np.random.default_rng(2).normal(size=(20, 3))
    got = err.rate_covariance_many(W)
    for w, c in zip(W, got, strict=True):
        want = err.rate_covariance(w)
        assert np.max(np.abs(c - want)) <= 1e-12 * np.max(np.abs(want))
