"""Parity design: Potter's basis, the optimal robust one of eqs. (6)–(7), the paper's
leave-one-out and leave-two-out vectors of eqs. (12)–(15), and the subset projectors.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg

from .geometry import projection


def _orient(V: np.ndarray) -> np.ndarray:
    """Fix each row's sign (largest-magnitude entry positive) so designs are reproducible."""
    V = np.array(V, dtype=float)
    for row in V:
        k = int(np.argmax(np.abs(row)))
        if row[k] < 0:
            row *= -1.0
    return V


def potter(H: np.ndarray) -> np.ndarray:
    """Potter's parity matrix: V ((n−3)×n) with V H = 0 and V Vᵀ = I, eqs. (3)–(4)."""
    n = H.shape[0]
    U, s, _ = np.linalg.svd(H, full_matrices=True)
    rank = int(np.sum(s > 1e-10 * s[0]))
    return _orient(U[:, rank:].T) if rank < n else np.zeros((0, n))


def perpendicular_axes(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing h to a right-handed orthonormal frame (for misalignment)."""
    h = np.asarray(h, dtype=float)
    ref = np.array([1.0, 0.0, 0.0]) if abs(h[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u1 = np.cross(h, ref)
    u1 /= np.linalg.norm(u1)
    u2 = np.cross(h, u1)
    return u1, u2


def perpendicular_frames(H: np.ndarray) -> np.ndarray:
    """n×2×3: the two unit vectors ⟂ h_i along which misalignment is measured."""
    return np.array([np.vstack(perpendicular_axes(h)) for h in H])


def error_covariance(
    H: np.ndarray,
    misalignment_stddev: float,
    scale_factor_stddev: float,
    rate_covariance: np.ndarray | None = None,
) -> np.ndarray:
    """Covariance Q of the reading error (H_se H + H_me) ω of eq. (16), diagonal.

    For ω with second moment Ω (default I: a unit rate on every axis),
    Q_ii = σ_s² h_iᵀΩh_i + σ_m² (tr Ω − h_iᵀΩh_i), the second term the two
    misalignment components perpendicular to h_i.
    """
    Omega = np.eye(3) if rate_covariance is None else np.asarray(rate_covariance, dtype=float)
    along = np.einsum("ij,jk,ik->i", H, Omega, H)
    q = scale_factor_stddev**2 * along + misalignment_stddev**2 * (np.trace(Omega) - along)
    return np.diag(q)


def optimal_robust(
    H: np.ndarray,
    B: np.ndarray | None = None,
    uncertainty: np.ndarray | None = None,
) -> np.ndarray:
    """Optimal robust parity matrix, eqs. (6)–(7).

    Minimises v(HHᵀ + Q)vᵀ / v BBᵀ vᵀ: the generalized symmetric eigenproblem
    (HHᵀ + Q) vᵀ = λ BBᵀ vᵀ, keeping the eigenvectors of the n−3 smallest λ. The state
    term HHᵀ is enforced exactly (v H = 0) by solving the problem inside Potter's null
    space, so a large rate never leaks into parity; within it the basis is ordered by
    robustness to the sensor-error covariance Q (Lou, Willsky and Verghese 1986).
    The rows are BBᵀ-orthonormal, so V Vᵀ = I for B = I.
    """
    n = H.shape[0]
    V0 = potter(H)
    BBt = np.eye(n) if B is None else B @ B.T
    Q = np.zeros((n, n)) if uncertainty is None else np.asarray(uncertainty, dtype=float)
    a = V0 @ (H @ H.T + Q) @ V0.T
    b = V0 @ BBt @ V0.T
    a = 0.5 * (a + a.T)
    b = 0.5 * (b + b.T)
    _, W = scipy.linalg.eigh(a, b)
    return _orient(W.T @ V0)


def constrained_parity_vector(
    H: np.ndarray, excluded: Sequence[int], normalised: int
) -> np.ndarray:
    """Minimum-norm v with v H = 0, v(k) = 0 for k in `excluded`, v(normalised) = 1.

    The paper's isolation vectors: eq. (12) for one excluded sensor, eq. (15) for two.
    Solved as the minimum-norm solution of the stacked linear constraints.
    """
    n = H.shape[0]
    if normalised in excluded:
        raise ValueError("the normalised sensor cannot be an excluded one")
    C = np.vstack([H.T] + [np.eye(n)[k] for k in excluded] + [np.eye(n)[normalised]])
    d = np.zeros(C.shape[0])
    d[-1] = 1.0
    v, *_ = np.linalg.lstsq(C, d, rcond=None)
    if not np.allclose(C @ v, d, atol=1e-9):
        raise ValueError(
            f"no parity vector excludes {list(excluded)} and sees sensor {normalised}"
        )
    return v


def leave_one_out_closed_form(H: np.ndarray, k: int, l: int) -> np.ndarray:  # noqa: E741
    """v_k of eq. (14), the paper's closed form for eq. (12) (k excluded, v_k(l) = 1)."""
    n = H.shape[0]
    A = projection(H)
    HtHinv_Ht = np.linalg.solve(H.T @ H, H.T)
    ek, el = np.eye(n)[k], np.eye(n)[l]
    den = A[k, k] * A[l, l] - A[l, k] * A[k, l] - A[l, l] - A[k, k] + 1.0
    inner = HtHinv_Ht[:, k] * A[k, l] - HtHinv_Ht[:, l] * A[k, k] + HtHinv_Ht[:, l]
    num = ek * A[k, l] - el * (A[k, k] - 1.0) - H @ inner
    return num / den


def leave_one_out(H: np.ndarray, normalise_to: int | None = None) -> np.ndarray:
    """The n leave-one-out vectors of eq. (12), one row per excluded sensor k.

    Row k is blind to sensor k and normalised to 1 on sensor l, the first other sensor
    (the paper sets v(1) = 1) unless `normalise_to` names another.
    """
    n = H.shape[0]
    rows = []
    for k in range(n):
        l = normalise_to if normalise_to is not None and normalise_to != k else (1 if k == 0 else 0)  # noqa: E741
        rows.append(constrained_parity_vector(H, [k], l))
    return np.array(rows)


def leave_two_out(H: np.ndarray) -> dict[tuple[int, int], np.ndarray]:
    """The n(n−1)/2 leave-two-out vectors of eq. (15), keyed by the excluded pair."""
    n = H.shape[0]
    out: dict[tuple[int, int], np.ndarray] = {}
    for k in range(n):
        for j in range(k + 1, n):
            m = next(i for i in range(n) if i not in (k, j))
            out[(k, j)] = constrained_parity_vector(H, [k, j], m)
    return out


def subset_parity_basis(H: np.ndarray, excluded: Sequence[int]) -> np.ndarray:
    """Orthonormal basis of the parity space of the sensors not in `excluded`, embedded in
    n columns (zeros on `excluded`): the general hypothesis test of DESIGN.md.

    Shape (n − |S| − 3) × n (more rows if the remaining axes span less than 3-D, as ±x,
    ±y, ±z without the pair on x); empty when the remaining sensors have no redundancy.
    """
    n = H.shape[0]
    keep = [i for i in range(n) if i not in set(excluded)]
    if len(keep) <= 3:
        return np.zeros((0, n))
    V = potter(H[keep])  # more rows when the remaining axes span less than 3-D
    out = np.zeros((V.shape[0], n))
    out[:, keep] = V
    return out


def robust_subset_basis(V: np.ndarray, excluded: Sequence[int]) -> np.ndarray:
    """Orthonormal basis of the directions in the row space of V (orthonormal rows: the
    parity directions kept) that are blind to the sensors in `excluded`: the hypothesis
    test of `excluded` restricted to the kept directions. m − rank(V[:, S]) rows (none:
    the kept directions cannot test this hypothesis)."""
    S = list(excluded)
    if not V.shape[0]:
        return np.zeros((0, V.shape[1]))
    if not S:
        return np.array(V, dtype=float)
    # coefficients c with (cᵀV)[S] = 0: the null space of V[:, S]ᵀ, to an absolute
    # tolerance (V's rows are unit vectors: a direction with 1e-10 on a sensor is blind to it)
    _, s, Wt = np.linalg.svd(V[:, S].T, full_matrices=True)
    N = Wt[int(np.sum(s > 1e-9)):].T
    if not N.shape[1]:
        return np.zeros((0, V.shape[1]))
    out = N.T @ V
    out[:, S] = 0.0  # exactly blind, not to rounding
    return _orient(out)


def order_by_robustness(V: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows of V (orthonormal) rotated, within their span, to the eigenvectors of their
    error covariance V Q Vᵀ, most robust first (eqs. (6)–(7) inside one hypothesis' parity
    space); returns (rows, their error variances). In this basis the directions' errors are
    uncorrelated at the rates Q was designed for, so each can be widened by its own."""
    if not V.shape[0]:
        return np.array(V, dtype=float), np.zeros(0)
    a = V @ Q @ V.T
    vals, W = np.linalg.eigh(0.5 * (a + a.T))
    return _orient(W.T @ V), np.clip(vals, 0.0, None)


def reading_error_variances(H: np.ndarray, w: np.ndarray, misalignment_stddev: float,
                            scale_factor_stddev: float, bias_stddev: float) -> np.ndarray:
    """Each sensor's reading-error variance at the rate w under the error priors of eq.
    (16): σ_s² (h_iᵀw)² + σ_m² (‖w‖² − (h_iᵀw)²) + σ_b² (the diagonal of
    `error_covariance` at Ω = w wᵀ, plus the bias). Rows of H in the sensors' order."""
    along = (H @ w) ** 2
    return (scale_factor_stddev**2 * along
            + misalignment_stddev**2 * (float(w @ w) - along) + bias_stddev**2)


#: above this many stacked parity rows, the hypotheses' sums of squares are segment sums
#: (`HypothesisBank.statistics`), not a product with the indicator matrix
SEGMENT_SUMS_ROWS = 256


class RowSums:
    """The sum of squares of a stacked parity vector per hypothesis (the rows of each
    hypothesis' block): an indicator matrix for a small bank (one BLAS call),
    np.add.reduceat over the non-empty segments for a large one (the matrix is hypotheses
    × rows, mostly zeros: 137 × 1525 for 16 gyros, 8 times slower).

    Attributes
    ----------
    matrix : ndarray (hypotheses × rows)
        1 on each hypothesis' rows.
    reduce : bool
        Sum by np.add.reduceat (a large bank).
    """

    def __init__(self, dof: np.ndarray) -> None:
        rows = int(dof.sum())
        starts = np.concatenate([[0], np.cumsum(dof)[:-1]])
        self.matrix = np.zeros((dof.size, rows))
        for i, (s, d) in enumerate(zip(starts, dof, strict=True)):
            self.matrix[i, s : s + d] = 1.0
        self.reduce = rows > SEGMENT_SUMS_ROWS
        self._nonempty = dof > 0
        self._starts = starts[self._nonempty].astype(np.intp)

    def of(self, sq: np.ndarray) -> np.ndarray:
        """Per hypothesis, the sum of `sq` (rows) over its rows."""
        if not self.reduce:
            return self.matrix @ sq
        out = np.zeros(self._nonempty.size)
        out[self._nonempty] = np.add.reduceat(sq, self._starts)
        return out

    def of_many(self, sq: np.ndarray) -> np.ndarray:
        """`of` for each row of `sq` (B × rows): B × hypotheses."""
        if not self.reduce:
            return sq @ self.matrix.T
        out = np.zeros((sq.shape[0], self._nonempty.size))
        out[:, self._nonempty] = np.add.reduceat(sq, self._starts, axis=1)
        return out
