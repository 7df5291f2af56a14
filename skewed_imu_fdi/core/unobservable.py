"""The error directions parity cannot see (paper section 4's filter, its unobservable
subspace): at the nominal axes, cached per active set (the projector the compensation
error's covariance uses), and N(x̂) at the estimate, along which the filter's covariance
is put back to the prior after each update."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import lapack

from .parity import potter

if TYPE_CHECKING:
    from .compensation import CompensationFilter


class Unobservable:
    """The unobservable directions of a :class:`CompensationFilter`'s error states.

    An error δθ is invisible when the reading change it causes, D(δθ) ω with rows
    δs_i h_i + Σ_j δμ_ij u_ij, lies in the range of H for every ω (V D(δθ) = 0), and a bias
    change when V δb = 0. With scale factors and misalignments both estimated that is any
    linear map of the body rate (nine directions: a common rotation, scale and strain of
    the axes), plus the three biases in the range of H: each changes the readings by what a
    different body rate explains exactly. The parity Jacobian at the estimate is blind to
    them already (W A = 0), but as the estimate moves, so do they, and the filter's
    covariance along them shrinks without information (as EKF-SLAM's does along its
    unobservable directions). Parity does not care; the reconfigured rate does, so its
    covariance takes these directions at their prior (`engine`).
    """

    def __init__(self) -> None:
        self._projectors: dict[tuple[int, ...], np.ndarray] = {}
        self._nullspaces: dict[tuple[int, ...], np.ndarray] = {}
        #: N(x̂) of the last update: (active, the error states it was taken at, N)
        self._last: tuple[tuple[int, ...], np.ndarray, np.ndarray] | None = None

    def projector(self, f: CompensationFilter, active: tuple[int, ...]) -> np.ndarray:
        """I − N Nᵀ over the (scaled) error states, N spanning what parity cannot see at
        the nominal axes; cached per active set."""
        proj = self._projectors.get(active)
        if proj is None:
            proj = self._projectors[active] = self._projector(f, active)
        return proj

    def basis(self, f: CompensationFilter, active: tuple[int, ...]) -> np.ndarray:
        """N ((N−3) × d, orthonormal columns): I − N Nᵀ is `projector(f, active)`."""
        self.projector(f, active)
        return self._nullspaces[active]

    def _projector(self, f: CompensationFilter, active: tuple[int, ...]) -> np.ndarray:
        lay, est = f.layout, f.est
        act = list(active)
        V = potter(f.H[act])  # (n_a−3) × n_a
        r = V.shape[0]
        L = np.zeros((4 * r, lay.N - 3))  # [vec(V D) for the 3 rate axes; V δb]
        for j, i in enumerate(act):
            vi = V[:, j]
            if lay.sd_s > 0:
                L[: 3 * r, lay.i_s.start - 3 + i] = np.outer(vi, f.H[i] * lay.sd_s).ravel()
            if lay.sd_m > 0:
                for k, u in enumerate((est.U0[i], est.U1[i])):
                    col = lay.i_m.start - 3 + 2 * i + k
                    L[: 3 * r, col] = np.outer(vi, u * lay.sd_m).ravel()
            if lay.sd_b > 0:
                L[3 * r :, lay.i_b.start - 3 + i] = vi * lay.sd_b
        Nm = self._nullspaces[active] = _null_basis(f, L, act)
        return np.eye(lay.N - 3) - Nm @ Nm.T

    def at_estimate(self, f: CompensationFilter, active: tuple[int, ...]) -> np.ndarray:
        """N(x̂) ((N−3) × d, orthonormal): the error directions the parity part of the
        active readings cannot see at the current estimate, for any body rate.

        Those of `basis` with the estimated axes in place of the nominal ones: δθ with
        W D(δθ) ω = 0 for every ω (D's rows from the estimated Ht_i, u_i and 1 + s_i), and
        biases with W δb = 0, W = V(I − A A⁺) at the estimated axes A. With scale factors
        and misalignments both estimated they are known: `_axis_maps_and_biases`; else
        the null space of the parity's map of the error states."""
        lay = f.layout
        idx = f.index(active)
        act = idx.list
        if len(act) > 3 and lay.sd_s > 0 and lay.sd_m > 0:
            return _axis_maps_and_biases(f, act)
        A = f.est.A[act]
        W = idx.V - (idx.V @ A) @ lapack.dposv(A.T @ A, A.T)[1]
        r = W.shape[0]
        if not r:  # three sensors: parity sees none of their states
            owned = np.flatnonzero(np.isin(lay.owner[3:], act))
            Nm = np.zeros((lay.N - 3, owned.size))
            Nm[owned, np.arange(owned.size)] = 1.0
            return Nm
        L = np.zeros((4 * r, lay.N - 3))
        if idx.flat.size:  # vec(W[:, j] ⊗ ∂a_j/∂θ) for each axis state of active sensor j
            rows, cols = np.divmod(idx.flat, lay.N)
            L[: 3 * r, cols - 3] = np.einsum("rc,cd->rdc", W[:, rows],
                                             f.est.stack[idx.stack_rows]).reshape(3 * r, -1)
        if lay.sd_b > 0:
            L[3 * r :, lay.i_b.start - 3 + np.asarray(act)] = W * lay.sd_b
        return _null_basis(f, L, act)

    def now(self, f: CompensationFilter, active: tuple[int, ...]) -> np.ndarray:
        """N(x̂) at the current estimate: the last update's when the error states have not
        moved since (predict moves ω alone), else computed."""
        c = self._last
        if c is not None and c[0] == active and np.array_equal(c[1], f.x[3:]):
            return c[2]
        return self.at_estimate(f, active)

    def at_prior(self, f: CompensationFilter, active: tuple[int, ...]) -> None:
        """Put the filter's covariance along N(x̂) back to the prior's, uncorrelated with
        the rest.

        Parity never informs these directions, and the range part informs ω alone, so the
        prior is all that is known of them. The EKF's linearised updates were blind to the
        directions at their own estimates only, which move as the estimate does: each leaves
        information along the next estimate's (as EKF-SLAM's do along its unobservable
        directions; the remedy of observability-constrained filters). At ten times the
        paper's misalignment that spurious confidence made the parity innovations outgrow
        their covariance within a second. The prior is diagonal and the same within each
        group of states, so it maps span N into itself and P stays consistent."""
        Nm = self.at_estimate(f, active)
        self._last = (active, f.x[3:].copy(), Nm)
        if not Nm.shape[1]:
            return
        P = f.P
        Pee = P[3:, 3:]
        PN = Pee @ Nm
        # Pc Pee Pc with Pc = I − N Nᵀ, plus N (Nᵀ D N) Nᵀ with D the prior now
        PNt = PN @ Nm.T
        inner = Nm.T @ PN + Nm.T @ (f.prior[3:, None] * Nm)
        P[3:, 3:] = Pee - PNt - PNt.T + Nm @ inner @ Nm.T
        cross = P[:3, 3:] - (P[:3, 3:] @ Nm) @ Nm.T
        P[:3, 3:] = cross
        P[3:, :3] = cross.T
        f.P = 0.5 * (P + P.T)


def _axis_maps_and_biases(f: CompensationFilter, act: list[int]) -> np.ndarray:
    """N(x̂) with scale factors and misalignments both estimated, built: a common linear
    map M of the body rate changes each active axis a_j by Mᵀa_j, which sensor j's own
    scale-factor and misalignment states reach exactly (their ∂a_j/∂θ rows B_j span R³:
    c_j = B_j⁻ᵀ Mᵀ a_j), and the readings by A M ω, which a different body rate explains;
    a bias change A c likewise. The nine maps E_kl and, with biases estimated, the three
    c = e_k span the null space of the parity's map of the error states (its dimension is
    12 whenever that map has full rank 4(n_a − 3)); QR makes them orthonormal."""
    lay, est = f.layout, f.est
    a = np.asarray(act)
    n, na = lay.n, a.size
    A = est.A[a]  # n_a × 3
    B = np.stack([est.stack[a], est.stack[n + a], est.stack[2 * n + a]], axis=1)  # n_a×3×3
    G = np.linalg.inv(np.swapaxes(B, 1, 2))  # B_jᵀ⁻¹: c_j = G_j δa_j
    # E_klᵀ a_j = a_jk e_l: c_j = a_jk G_j[:, l], for the 9 maps (k, l)
    C = A[:, :, None, None] * np.swapaxes(G, 1, 2)[:, None, :, :]  # j, k, l, state
    maps = 9
    biases = 3 if lay.sd_b > 0 else 0
    X = np.zeros((lay.N - 3, maps + biases))
    C = C.reshape(na, maps, 3)
    X[lay.i_s.start - 3 + a, :maps] = C[:, :, 0]
    X[lay.i_m.start - 3 + 2 * a, :maps] = C[:, :, 1]
    X[lay.i_m.start - 2 + 2 * a, :maps] = C[:, :, 2]
    if biases:
        X[lay.i_b.start - 3 + a, maps:] = A / lay.sd_b
    qr, tau, _, _ = lapack.dgeqrf(X)  # numpy's QR, without its call overhead
    return lapack.dorgqr(qr, tau)[0]


def _null_basis(f: CompensationFilter, L: np.ndarray, act: list[int]) -> np.ndarray:
    """Orthonormal basis ((N−3) × d) of the error states, among the active sensors', that
    L maps to zero."""
    owned = np.isin(f.layout.owner[3:], act)
    _, sv, vt = np.linalg.svd(L[:, owned])
    rank = int(np.sum(sv > 1e-9 * max(sv.max(initial=0.0), 1e-300)))
    Nm = np.zeros((f.layout.N - 3, vt.shape[0] - rank))
    Nm[owned] = vt[rank:].T
    return Nm
