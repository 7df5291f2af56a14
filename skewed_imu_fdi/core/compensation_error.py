"""What the compensation filter's remaining uncertainty does to the tests and to the rate
(DESIGN.md, 'Compensation error'), evaluated at every epoch's own rate.

The error of the compensated readings is Φ(ω) δθ, δθ the error of the estimated axis and
bias errors (covariance P_θ, the filter's P[3:, 3:]) and Φ affine in ω: Φ(ω) = Σ_a [1, ω]_a Φ_a.
So with a square root P_θ = L Lᵀ, refreshed at each filter update, each epoch's covariances
are one small product:

- parity (whitened): C(ω) = M Mᵀ, M = Σ_a [1, ω]_a W Φ_a L / σ; the tests of a k-sample
  mean widen by λ_max(C) (eqs. (8)–(15) with σ² → σ²(1/k + λ));
- rate: Cov ω̂ = σ² (AᵀA)⁻¹ + M_r M_rᵀ, M_r = Σ_a [1, ω]_a A⁺ Φ_a [Pc L | N]: what parity sees
  of δθ as the filter knows it (Pc), what it cannot see at the prior (N).

Shapes (n_a active sensors, r = n_a − 3 parity rows, e = N − 3 error states):
    rate_factor   (4, 3·(e + e_N))  the M_r terms, one row per a ∈ {1, ωx, ωy, ωz}
    rate_noise    (3, 3)            σ² (AᵀA)⁻¹
    parity_factor (4, r·e) or None  the M terms (None: no parity rows)
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from .compensation import CompensationFilter, Linearisation

#: below this k·trace(C) the trace stands in for λ_max (the widening factor then differs from
#: the exact one by under 1 %)
TRACE_BOUND = 0.02
#: a cached λ stands in, grown by how far ω moved, while that moves √λ by at most this share
CACHE_MOVE = 0.05


class CompensationError:
    """The error terms of one filter, for the active set of its last linearisation."""

    def __init__(self, flt: CompensationFilter, sigma: float, slots: int = 3) -> None:
        self.filter = flt
        self.sigma = sigma
        ne = flt.layout.N - 3
        self._jitter = 1e-12 * np.eye(ne)
        self._lower = np.tri(ne)  # the lower triangle, to clear what dpotrf leaves above it
        self._rate_root: dict[tuple[int, ...], np.ndarray] = {}  # buffers of [Pc L | N]
        self._w1 = np.ones(4)  # [1, ω], the affine argument of the error terms
        self.rate_factor: np.ndarray | None = None
        self.rate_noise = np.zeros((3, 3))
        self.parity_factor: np.ndarray | None = None
        self._basis_root: tuple[np.ndarray, np.ndarray] = (np.zeros((4, 0, ne)), np.eye(ne))
        self._row_factor: tuple[np.ndarray, np.ndarray, int] | None = None
        self._parity_factor_norm = 0.0  # ‖[F_x; F_y; F_z]‖: how fast M moves with ω
        self._parity_rows = 0
        #: per slot (a caller's stream of rates: this epoch's test, the window's, ...), the
        #: last λ computed: (factor, ω, √λ, whether λ was solved or its trace bound)
        self._cached: list[tuple[np.ndarray, np.ndarray, float, bool] | None] = [None] * slots
        #: the active set the terms are for (None: not computed yet)
        self.active: tuple[int, ...] | None = None

    def refresh(self, lin: Linearisation) -> None:
        """The terms from the filter's covariance as it is now. Refreshed after each update,
        they hold until the next update's epoch included: that epoch's rate and tests still
        use the estimates the previous update made."""
        flt = self.filter
        basis = flt.error_jacobian_basis(lin.active)  # 4 × n_a × N−3, rad/s per state
        # the jitter: a bias without an initial prior starts at variance 0
        L, info = lapack.dpotrf(flt.P[3:, 3:] + self._jitter, lower=1)
        if info:  # not positive definite to working precision: a symmetric square root
            vals, vecs = np.linalg.eigh(flt.P[3:, 3:])
            L = vecs * np.sqrt(np.clip(vals, 0.0, None))
        else:
            L *= self._lower
        Lr = self._rate_root.get(lin.active)
        if Lr is None:  # [Pc L | N], N fixed per active set
            Nb = flt.unobservable_basis(lin.active)
            Lr = self._rate_root[lin.active] = np.hstack([np.zeros((Nb.shape[0],) * 2), Nb])
        np.matmul(flt.observable_projector(lin.active), L, out=Lr[:, : L.shape[1]])
        self.rate_factor = ((lin.A_pinv @ basis) @ Lr).reshape(4, -1)
        self.rate_noise = self.sigma**2 * lin.AtA_inv
        self._basis_root = (basis, L)  # for row_uncertainty
        self._row_factor = None
        r = lin.W.shape[0]
        self._parity_rows = r
        if r:
            WPhiL = (lin.W @ basis) @ L  # 4 × r × N−3
            F = self.parity_factor = WPhiL.reshape(4, -1) / self.sigma  # whitened
            self._parity_factor_norm = math.sqrt(float(np.sum(F[1:] * F[1:])))
        else:
            self.parity_factor = None
        self.active = lin.active

    def rate_covariance(self, w: np.ndarray) -> np.ndarray:
        """Cov ω̂ = σ² (AᵀA)⁻¹ + G Φ(ω) P_θ Φ(ω)ᵀ Gᵀ at the rate ω (3 × 3)."""
        w1 = self._w1
        w1[1:] = w
        M = (w1 @ self.rate_factor).reshape(3, -1)
        return self.rate_noise + M @ M.T

    def parity_uncertainty(self, w: np.ndarray, k: int, slot: int) -> float:
        """λ_max of C(ω) = W Φ(ω) P_θ Φ(ω)ᵀ Wᵀ / σ², the parity covariance of the compensation
        error at rate ω, in units of σ²: the tests of a k-sample mean widen by it (a mean of
        residuals taken at rates ω_i has the error Φ(ω̄)δθ, so a window passes its mean rate).

        λ_max = s², s the largest singular value of M. Cheaper upper bounds stand in where
        they are close: the trace ‖M‖² while k·trace is below TRACE_BOUND, and
        (v₀ + ‖ω − ω₀‖ ‖F_ω‖)² from the last value v₀² of the same `slot` under the same
        factor while that bound moves v₀ by at most CACHE_MOVE, λ by at most 10 % (singular
        values and the Frobenius norm move by at most ‖ΔM‖ ≤ ‖Δω‖ ‖F_ω‖: Weyl,
        Cauchy–Schwarz)."""
        F = self.parity_factor
        if F is None:
            return 0.0
        cached = self._cached[slot]
        # a trace stands in for λ only while k·trace is small: for a larger k, solve
        if cached is not None and cached[0] is F and \
                (cached[3] or k * cached[2] ** 2 <= TRACE_BOUND):
            d = w - cached[1]
            move = math.sqrt(float(d @ d)) * self._parity_factor_norm
            if move <= CACHE_MOVE * cached[2]:
                return (cached[2] + move) ** 2
        w1 = self._w1
        w1[1:] = w
        M = w1 @ F
        tr = float(M @ M)
        exact = k * tr > TRACE_BOUND
        if exact:
            Mr = M.reshape(self._parity_rows, -1)
            lam = max(float(lapack.dsyevd(Mr @ Mr.T, compute_v=0)[0][-1]), 0.0)
        else:
            lam = tr
        self._cached[slot] = (F, w.copy(), math.sqrt(lam), exact)
        return lam

    def row_uncertainty(self, R: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The variance of each row of R (parity rows over the active sensors) of the
        compensation error at rate w, in units of σ²: ‖(R Φ(ω) L)_r‖² / σ², the diagonal of
        R Φ(ω) P_θ Φ(ω)ᵀ Rᵀ / σ² (parity_widening per_direction). Its factor is kept while
        neither R nor the filter's covariance changes."""
        basis, L = self._basis_root
        cached = self._row_factor
        if cached is None or cached[0] is not R:
            G = (R @ basis) @ L / self.sigma  # 4 × rows × e
            cached = self._row_factor = (R, G.reshape(4, -1), G.shape[1])
        w1 = self._w1
        w1[1:] = w
        M = (w1 @ cached[1]).reshape(cached[2], -1)
        return np.einsum("ij,ij->i", M, M)

    def parity_uncertainty_many(self, W: np.ndarray, k: np.ndarray | int, slot: int
                                ) -> tuple[np.ndarray, list[tuple[int, tuple | None]]]:
        """`parity_uncertainty` of each row of W (B × 3) in turn, as that sequence of calls
        gives it (to rounding), with the cached bound tested for all rows at once and a call
        only where it does not hold. Returns the values and, per call, (row, the slot's
        cache after it), for :meth:`restore_cache`."""
        B = W.shape[0]
        out = np.zeros(B)
        calls: list[tuple[int, tuple | None]] = []
        F = self.parity_factor
        if F is None:
            return out, calls
        ks = np.broadcast_to(np.asarray(k), (B,))
        e = 0
        while e < B:
            cached = self._cached[slot]
            if cached is not None and cached[0] is F:
                v0 = cached[2]
                d = W[e:] - cached[1]
                move = np.sqrt(np.einsum("ij,ij->i", d, d)) * self._parity_factor_norm
                hit = move <= CACHE_MOVE * v0
                if not cached[3]:
                    hit &= ks[e:] * v0 * v0 <= TRACE_BOUND
                miss = np.flatnonzero(~hit)
                stop = e + (int(miss[0]) if miss.size else B - e)
                out[e:stop] = (v0 + move[: stop - e]) ** 2
                e = stop
                if e == B:
                    break
            out[e] = self.parity_uncertainty(W[e], int(ks[e]), slot)
            calls.append((e, self._cached[slot]))
            e += 1
        return out, calls

    def cache(self, slot: int) -> tuple | None:
        """The slot's cached λ (for :meth:`restore_cache`)."""
        return self._cached[slot]

    def restore_cache(self, slot: int, before: tuple | None,
                      calls: list[tuple[int, tuple | None]], rows: int) -> None:
        """The slot's cache as if only the first `rows` rows of a `parity_uncertainty_many`
        had been asked for (`before`: the cache before it)."""
        entry = before
        for row, after in calls:
            if row >= rows:
                break
            entry = after
        self._cached[slot] = entry

    def rate_covariance_many(self, W: np.ndarray) -> np.ndarray:
        """`rate_covariance` of each row of W (B × 3): B × 3 × 3."""
        W1 = np.empty((W.shape[0], 4))
        W1[:, 0] = 1.0
        W1[:, 1:] = W
        M = (W1 @ self.rate_factor).reshape(W.shape[0], 3, -1)
        return self.rate_noise + M @ np.transpose(M, (0, 2, 1))

    def error_covariance(self, active: tuple[int, ...]) -> np.ndarray:
        """Covariance of the (scaled) error states for the rate of `active`: what parity can
        see, as the filter knows it; what it cannot, at the prior (scaled states: the prior
        is I)."""
        flt = self.filter
        Pc = flt.observable_projector(active)
        return Pc @ flt.P[3:, 3:] @ Pc + (np.eye(Pc.shape[0]) - Pc)
