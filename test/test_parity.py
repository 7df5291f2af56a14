"""Parity designs: V H = 0, V Vᵀ = I, the paper's eqs. (12)–(15) and their closed form (14)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from skewed_imu_fdi.core import parity
from skewed_imu_fdi.core.geometry import cone5, dodecahedron6


def _random_geometry(n: int, seed: int) -> np.ndarray:
    H = np.random.default_rng(seed).normal(size=(n, 3))
    return H / np.linalg.norm(H, axis=1)[:, None]


GEOMETRIES = {
    "dodecahedron6": dodecahedron6()[1],
    "cone5": cone5()[1],
    "random7": _random_geometry(7, 1),
    "random12": _random_geometry(12, 2),
}


@pytest.mark.parametrize("name", GEOMETRIES)
@pytest.mark.parametrize("design", ["potter", "optimal_robust", "optimal_robust_uncertain"])
def test_every_design_is_an_orthonormal_parity_basis(name: str, design: str) -> None:
    H = GEOMETRIES[name]
    n = H.shape[0]
    if design == "potter":
        V = parity.potter(H)
    elif design == "optimal_robust":
        V = parity.optimal_robust(H)
    else:
        V = parity.optimal_robust(H, uncertainty=parity.error_covariance(H, 3e-3, 1e-3))
    assert V.shape == (n - 3, n)
    np.testing.assert_allclose(V @ H, 0.0, atol=1e-12)
    np.testing.assert_allclose(V @ V.T, np.eye(n - 3), atol=1e-12)


def test_optimal_robust_orders_directions_by_robustness() -> None:
    H = GEOMETRIES["random7"]
    Q = parity.error_covariance(H, 3e-3, 1e-3, rate_covariance=np.diag([4.0, 0.1, 0.1]))
    V = parity.optimal_robust(H, uncertainty=Q)
    sens = np.einsum("ij,jk,ik->i", V, Q, V)
    assert np.all(np.diff(sens) >= -1e-15), "rows not ordered by sensitivity to sensor errors"
    # and the most robust row beats Potter's best row
    assert sens[0] <= np.einsum("ij,jk,ik->i", parity.potter(H), Q, parity.potter(H)).min()


def test_optimal_robust_spans_potters_space() -> None:
    H = GEOMETRIES["random12"]
    P1 = parity.potter(H).T @ parity.potter(H)
    V = parity.optimal_robust(H, B=np.diag(np.linspace(1.0, 2.0, 12)))
    P2 = V.T @ np.linalg.pinv(V @ V.T) @ V
    np.testing.assert_allclose(P1, P2, atol=1e-10)


@pytest.mark.parametrize("name", GEOMETRIES)
def test_leave_one_out_meets_eq_12_and_matches_closed_form_14(name: str) -> None:
    H = GEOMETRIES[name]
    n = H.shape[0]
    V = parity.leave_one_out(H)
    for k in range(n):
        v = V[k]
        l = 1 if k == 0 else 0  # noqa: E741  (the paper's v(1) = 1)
        np.testing.assert_allclose(v @ H, 0.0, atol=1e-12)
        assert abs(v[k]) < 1e-12
        assert v[l] == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(v, parity.leave_one_out_closed_form(H, k, l), atol=1e-10)


@pytest.mark.parametrize("name", ["dodecahedron6", "random7"])
def test_leave_two_out_meets_eq_15(name: str) -> None:
    H = GEOMETRIES[name]
    n = H.shape[0]
    vecs = parity.leave_two_out(H)
    assert len(vecs) == n * (n - 1) // 2
    for (k, j), v in vecs.items():
        np.testing.assert_allclose(v @ H, 0.0, atol=1e-12)
        assert abs(v[k]) < 1e-12 and abs(v[j]) < 1e-12
        m = next(i for i in range(n) if i not in (k, j))
        assert v[m] == pytest.approx(1.0)


def test_leave_one_out_vector_is_minimum_norm_in_its_subspace() -> None:
    H = GEOMETRIES["dodecahedron6"]
    k, l = 2, 0  # noqa: E741
    v = parity.constrained_parity_vector(H, [k], l)
    B = parity.subset_parity_basis(H, [k])  # 2-D space of vectors blind to sensor k
    # v is the projection of e_l on that space, scaled so v[l] = 1
    p = B.T @ B[:, l]
    np.testing.assert_allclose(v, p / p[l], atol=1e-12)


def test_subset_bases_are_blind_to_their_sensors() -> None:
    H = GEOMETRIES["random7"]
    subsets = [S for size in (1, 2) for S in itertools.combinations(range(7), size)]
    for S in subsets:
        B = parity.subset_parity_basis(H, S)
        assert B.shape == (7 - len(S) - 3, 7)
        np.testing.assert_allclose(B[:, list(S)], 0.0, atol=0)
        np.testing.assert_allclose(B @ H, 0.0, atol=1e-12)
        np.testing.assert_allclose(B @ B.T, np.eye(B.shape[0]), atol=1e-12)


def test_no_parity_vector_error() -> None:
    H = GEOMETRIES["cone5"]
    with pytest.raises(ValueError, match="no parity vector"):
        parity.constrained_parity_vector(H, [0, 1], 2)  # 3 sensors left: no relation
