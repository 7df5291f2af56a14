"""Parity-vector compensation by nonlinear filtering (paper section 4).

An extended Kalman filter on the measurement model (16)

    m_i = (1 + s_i)(h_i + μ_i1 u_i1 + μ_i2 u_i2) · ω + b_i + η_i

with state x = [ω, s, μ, b] (17): ω a random walk (18), scale factors and misalignments
constant, the biases random walks of density `bias_random_walk` (bias instability: constant
when it is 0, as in the paper). Its estimates give the compensated parity vector
p* = V(m − m̂(x̂)) of eq. (19), which tends to V η once they converge, so the decision tests
keep constant thresholds.

Numerics. The state is scaled (errors in units of their prior σ, readings whitened by the
noise σ) and each epoch's measurement is split by an orthogonal transform into its parity
part (blind to ω at the linearisation point, informs the error states) and its range part
(informs ω): two sequential Joseph-form updates of the same linearised model. This keeps
the update well conditioned even when ω's process noise is many orders of magnitude above
the sensor noise (a maneuvering robot with good gyros). Small dense solves go straight to
LAPACK (Cholesky), whose call overhead is a fraction of numpy.linalg's at these sizes.

Only the parity part updates the error states: what the range part could say about them
is indistinguishable from the body rate (see `update`). Nor does the parity part know
anything of the twelve error directions it cannot see at the estimate (a common linear map
of the axes, the biases in their range): after each update the covariance along them is
put back to the prior's (`unobservable.Unobservable.at_prior`). Without that, the EKF gains spurious
confidence there as the estimate, and with it those directions, moves, and its parity
innovations outgrow their covariance (README, 'Compensation'). Protection against absorbing a
fault: `update(..., freeze_errors=True)` skips the parity update, so nothing the tests find
suspicious reaches the error estimates; the rows of excluded sensors are dropped and their
states get no gain at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .compensation_state import SensorEstimates, StateLayout
from .parity import perpendicular_frames, potter
from .unobservable import Unobservable


@dataclass
class Linearisation:
    """One epoch's linearised measurement, shared by the tests and the update."""

    active: tuple[int, ...]
    innovation: np.ndarray  # whitened m − m̂(x̂⁻) of the active sensors
    J: np.ndarray  # whitened, scaled Jacobian (n_a × N)
    A: np.ndarray  # estimated effective axes of the active sensors (n_a × 3)
    AtA: np.ndarray  # AᵀA
    AtA_inv: np.ndarray  # (AᵀA)⁻¹
    A_pinv: np.ndarray  # (AᵀA)⁻¹Aᵀ
    W: np.ndarray  # parity rows blind to A: W A = 0 (the parity part of the measurement)
    Jp: np.ndarray  # W J: the parity part's Jacobian (its ω columns vanish)
    Rp: np.ndarray  # W Wᵀ + second_order_covariance: the parity part's noise (whitened)
    Sp: np.ndarray  # covariance of the parity innovation (whitened)
    rate: np.ndarray  # least-squares rate through the estimated axes, rad/s


class _ActiveIndex:
    """Per active sensor set: its nominal parity rows and where the Jacobian's error
    columns sit (one flat scatter per epoch instead of one assignment per group)."""

    def __init__(self, f: CompensationFilter, active: tuple[int, ...]) -> None:
        lay = f.layout
        act = np.asarray(active, dtype=int)
        na = act.size
        self.list = list(active)
        self.V = potter(f.H[self.list])
        rows = np.arange(na)
        flat: list[np.ndarray] = []
        stack_rows: list[np.ndarray] = []  # rows of the filter's [Ht; U0; U1] stack
        if lay.sd_s > 0:
            flat.append(rows * lay.N + lay.i_s.start + act)
            stack_rows.append(act)
        if lay.sd_m > 0:
            flat.append(rows * lay.N + lay.i_m.start + 2 * act)
            flat.append(rows * lay.N + lay.i_m.start + 2 * act + 1)
            stack_rows += [lay.n + act, 2 * lay.n + act]
        self.flat = np.concatenate(flat) if flat else np.zeros(0, dtype=int)
        self.stack_rows = np.concatenate(stack_rows) if stack_rows else np.zeros(0, dtype=int)
        # constant part of the whitened Jacobian: the bias columns
        self.template = np.zeros((na, lay.N))
        if lay.sd_b > 0:
            self.template[rows, lay.i_b.start + act] = lay.sd_b / f.sigma
        # the same places in an n_a × (N−3) error Jacobian (no ω columns), for the basis
        ne = lay.N - 3
        self.flat_errors = (self.flat // lay.N) * ne + (self.flat % lay.N) - 3
        self.bias_part = self.template[:, 3:] * f.sigma  # ∂m/∂b, rad/s per scaled state


class CompensationFilter:
    """EKF estimating body rate, scale factors, misalignments and biases, eqs. (16)–(18).

    State layout (`compensation_state.StateLayout`; N = 3 + n_s + 2 n_μ + n_b, a group
    whose prior σ is 0 is left out), every state in units of its prior σ:

        x[0:3]   ω          body rate, rad/s (unscaled; a random walk of density `q`, (18))
        x[i_s]   s_i        scale-factor errors, one per sensor, / scale_factor_stddev
        x[i_m]   μ_i1, μ_i2 misalignments about the sensor's frame u_i1, u_i2 (`U`), row by
                            row, / misalignment_stddev
        x[i_b]   b_i        biases, / bias_stddev (or / bias_random_walk·1 s if that is 0)

    Attributes
    ----------
    H : ndarray (n, 3)
        Nominal unit sensor axes h_i.
    U : ndarray (n, 2, 3)
        Each sensor's perpendicular frame [u_i1, u_i2] (misalignment axes).
    layout : StateLayout
        Where each state sits in x (N, `i_s`, `i_m`, `i_b`, the sensor that owns it), the
        σ it is scaled by and the prior variances.
    x, P : ndarray (N,), ndarray (N, N)
        The state estimate and its covariance (scaled states).
    prior : ndarray (N,)
        The prior variances as they are now (the biases' grow by their random walk).
    est : SensorEstimates
        The physical estimates at x (scale factors, misalignments, biases, axes).
    unobservable : Unobservable
        The error directions parity cannot see, at the nominal axes and at x̂.
    sigma, q : float
        The sensor noise σ (rad/s) and the rate's process noise density.
    last_stamp_ns : int or None
        The stamp of the last `predict` (None before the first).

    One epoch: `predict(stamp)` (ω's random walk and the biases' over the elapsed stamp
    time), `linearise(m, active)` (a :class:`Linearisation`, shared with the tests), then
    `update(lin, ...)`. `effective_axes()` (n, 3) and `biases()` (n,) are the physical
    estimates the parity design and the rate use.
    """

    def __init__(
        self,
        H: np.ndarray,
        *,
        noise_stddev: float,
        misalignment_stddev: float,
        scale_factor_stddev: float,
        bias_stddev: float,
        rate_process_noise: float,
        bias_random_walk: float = 0.0,
        initial_rate_stddev: float = 10.0,
    ) -> None:
        self.H = np.asarray(H, dtype=float)
        self.U = perpendicular_frames(self.H)  # n×2×3
        self.sigma = float(noise_stddev)
        self.q = float(rate_process_noise)
        self.layout = lay = StateLayout.build(
            H.shape[0], scale_factor_stddev=scale_factor_stddev,
            misalignment_stddev=misalignment_stddev, bias_stddev=bias_stddev,
            bias_random_walk=bias_random_walk, initial_rate_stddev=initial_rate_stddev)
        self.x = np.zeros(lay.N)
        self.P = np.diag(lay.P0)
        #: the prior's variances as they are now (the biases' grow by their random walk):
        #: what the states parity cannot see are known to
        self.prior = lay.P0.copy()
        self._eye = np.eye(lay.N)
        self._eye3 = np.eye(3)
        self._index: dict[tuple[int, ...], _ActiveIndex] = {}
        self._frozen: dict[tuple[int, ...], np.ndarray] = {}
        self.last_stamp_ns: int | None = None
        self.unobservable = Unobservable()
        self.est = SensorEstimates(self.H, self.U, lay)
        self.est.refresh(self.x)

    def restart_sensor(self, i: int) -> None:
        """Forget what was learnt of sensor i's errors (a repaired or replaced gyro): its
        states back to zero at their prior variance, uncorrelated with the others."""
        own = np.flatnonzero(self.layout.owner == i)
        if not own.size:
            return
        self.x[own] = 0.0
        self.P[own, :] = 0.0
        self.P[:, own] = 0.0
        self.P[own, own] = self.layout.P0[own]
        self.prior[own] = self.layout.P0[own]
        self.est.refresh(self.x)

    # ------------------------------------------------------------ unobservable directions
    def observable_projector(self, active: tuple[int, ...]) -> np.ndarray:
        """I − N Nᵀ at the nominal axes (:class:`unobservable.Unobservable`)."""
        return self.unobservable.projector(self, active)

    def unobservable_basis(self, active: tuple[int, ...]) -> np.ndarray:
        """N at the nominal axes: I − N Nᵀ is `observable_projector(active)`."""
        return self.unobservable.basis(self, active)

    def unobservable_at_estimate(self, active: tuple[int, ...]) -> np.ndarray:
        """N(x̂): what the parity part of the active readings cannot see at the estimate."""
        return self.unobservable.at_estimate(self, active)

    def unobservable_now(self, active: tuple[int, ...]) -> np.ndarray:
        """N(x̂) at the current estimate (the last update's while the errors stay)."""
        return self.unobservable.now(self, active)

    @property
    def rate(self) -> np.ndarray:
        return self.x[:3]

    def biases(self) -> np.ndarray:
        return self.est.b

    def effective_axes(self) -> np.ndarray:
        """Estimated (I + Ĥ_se)(H + Ĥ_me), eq. (16)."""
        return self.est.A

    # ------------------------------------------------------------------------- filter
    def predict(self, stamp_ns: int) -> None:
        """ω random walk (18): its covariance grows by q² dt; each bias's by q_b² dt (bias
        instability); scale factors and misalignments are constant."""
        if self.last_stamp_ns is not None:
            dt = max(0.0, (stamp_ns - self.last_stamp_ns) * 1e-9)
            self.P[:3, :3] += self._eye3 * (self.q * self.q * dt)
            lay = self.layout
            if lay.q_b:
                self.P[lay.bias_diag, lay.bias_diag] += lay.q_b * dt
                self.prior[lay.bias_diag] += lay.q_b * dt
        self.last_stamp_ns = stamp_ns

    def index(self, active: tuple[int, ...]) -> _ActiveIndex:
        """The active set's parity rows and Jacobian places (cached)."""
        idx = self._index.get(active)
        if idx is None:
            idx = self._index[active] = _ActiveIndex(self, active)
        return idx

    def error_jacobian(self, active: tuple[int, ...], w: np.ndarray) -> np.ndarray:
        """∂m/∂θ of the active readings at rate w, per scaled error state (rad/s), n_a × N−3."""
        return self._jacobian(self.index(active), self.est.A[list(active)], w, 1.0)[:, 3:]

    def _jacobian(self, idx: _ActiveIndex, A: np.ndarray, w: np.ndarray,
                  scale: float) -> np.ndarray:
        J = idx.template * (scale * self.sigma)  # the template is whitened (scale 1/σ)
        J[:, :3] = A * scale
        if idx.flat.size:
            J.flat[idx.flat] = (self.est.stack[idx.stack_rows] @ w) * scale
        return J

    def linearise(self, m: np.ndarray, active: tuple[int, ...]) -> Linearisation:
        """Innovation, Jacobian and the parity/range split of this epoch's readings.

        The parity part uses W = V(I − A A⁺), the nominal parity rows made blind to the
        estimated axes A, so it does not see ω at the linearisation point; the range part
        uses Aᵀ. Their noises are uncorrelated (W A = 0), so they update one after the other.
        The error-state columns are evaluated at this epoch's least-squares rate rather than
        the random-walk prediction, which may lag a maneuver by far more than the noise.
        """
        idx = self.index(active)
        act = idx.list
        inv_sig = 1.0 / self.sigma
        A = self.est.A[act]
        y = m[act] - self.est.b[act]
        At = A.T
        AtA = At @ A
        AtA_inv = lapack.dposv(AtA, self._eye3)[1]
        A_pinv = AtA_inv @ At
        w_lin = A_pinv @ y
        W = idx.V - (idx.V @ A) @ A_pinv
        J = self._jacobian(idx, A, w_lin, inv_sig)
        Jp = W @ J  # blind, exactly, to the unobservable directions at the estimate (W A = 0)
        Jpe = Jp[:, 3:]
        Rp = W @ W.T
        if self.layout.N > 3 and W.shape[0]:
            Rp = Rp + self.second_order_covariance(idx, W, J, A_pinv, AtA_inv, w_lin)
        return Linearisation(active, (y - A @ self.x[:3]) * inv_sig, J, A, AtA, AtA_inv, A_pinv,
                             W, Jp, Rp, Jpe @ self.P[3:, 3:] @ Jpe.T + Rp, w_lin)

    def second_order_covariance(self, idx: _ActiveIndex, W: np.ndarray, J: np.ndarray,
                                A_pinv: np.ndarray, AtA_inv: np.ndarray,
                                w: np.ndarray) -> np.ndarray:
        """Covariance (whitened) of what the linearised parity measurement leaves out, at
        second order in the errors.

        The error columns are taken at the least-squares rate w, whose own error
        δω = A⁺(J_θ δθ + n) is of the order of the errors times the rate, and the axes are
        bilinear in scale factor and misalignment: the parity misses
        e_r = δθᵀ T_r δθ − (W D(δθ) A⁺ n)_r, T_r = R_r − Σ_k (W Φ_k)_rᵀ G_k (an outer product:
        T[r, e, f] = −Σ_k (W Φ_k)[r, e] G[k, f]) with G = A⁺ J_θ, and R_r the scale factor ×
        misalignment products: R_r[s_i, μ_ij] = σ_s σ_μ W[r, i] (u_ij·w), w in place of ω
        (not symmetrised; the traces below do not need it). For δθ ~ N(0, P), P over the
        errors parity can see (projected off N(x̂)):
        Cov(e_r, e_s) = tr(T_r P T_sᵀ P) + tr(T_r P T_s P)
        + Σ_kl σ²(AᵀA)⁻¹_kl (W Φ_k P Φ_lᵀ Wᵀ)_rs. With the errors at the paper's priors and a
        0.5 rad/s turn this is about ten σ² on the cone: left out, the EKF takes it for
        information, and in the start-ups that alarmed its estimates had drifted from the
        truth while it claimed them within a few σ.

        It is taken as white, as a Gaussian second-order filter takes it, though for a fixed
        δθ it follows ω: in a steady turn the rate error's directions are never learnt (they
        are the range part, absorbed by ω) and it stays near its start-up value, so there
        the filter is pessimistic (its normalised innovation 0.1–0.6 of its degrees of
        freedom, `test_in_a_steady_turn_the_parity_noise_is_pessimistic_never_optimistic`);
        it shrinks once the motion has shown the errors. Its mean, tr(T_r P), is left in
        (zero at the priors' estimate, 0.75 σ at an estimate 1 σ off; subtracting it, tried,
        freed one of the three cone start-ups of 300 that alarm, not the others)."""
        if not idx.flat.size:  # biases alone: the columns do not depend on the rate
            return np.zeros((W.shape[0], W.shape[0]))
        sig = self.sigma
        Pe = self.P[3:, 3:]
        Nm = self.unobservable_now(tuple(idx.list))
        if Nm.shape[1]:
            # Along N(x̂) an error is, to first order, a common map of the axes, and the
            # orbit of such maps is absorbed by the rate exactly: the data only ever see the
            # observable error equivalent to it, so its prior spread is no noise the parity
            # meets (left in, it was most of S; what the straight line along N(x̂) leaves at
            # second order, 0.4 σ², is left out).
            PN = Pe @ Nm
            Pe = Pe - PN @ Nm.T - Nm @ PN.T + Nm @ (Nm.T @ PN) @ Nm.T
        G = A_pinv @ J[:, 3:] * sig  # rad/s per scaled state
        phi = self.error_jacobian_basis(tuple(idx.list))[1:]  # Φ_x, Φ_y, Φ_z
        r, ne = W.shape[0], Pe.shape[0]
        M = (W @ phi).reshape(3 * r, ne)  # rows (k, r): (W Φ_k)_r
        # T_r = L_r Qᵀ, one Q for every row r: L_r = [−(W Φ_k)_rᵀ | e_{s_i} W[r, i]] and
        # Q = [Gᵀ | R], R's column i the misalignment columns of sensor i times
        # σ_s σ_μ (u_ij·w). The traces then need only q × q products (q = 3 + n_a).
        PM = Pe @ M.T  # ne × 3r, columns (k, r)
        Q, scale_factors = self._shared_factor(idx, G, w)
        q = Q.shape[1]
        # L_r and P L_r, row r at [r]: columns a < 3 from −(W Φ_a)_rᵀ, a ≥ 3 the scale-factor
        # state of sensor a − 3 times W[r, a − 3]
        L = np.zeros((r, ne, q))
        L[:, :, :3] = -M.reshape(3, r, ne).transpose(1, 2, 0)
        PL = np.empty((r, ne, q))
        PL[:, :, :3] = -PM.reshape(ne, 3, r).transpose(2, 0, 1)
        if scale_factors is not None:
            cs, cols = scale_factors
            L[np.arange(r)[:, None], cs[None, :], cols[None, :]] = W
            PL[:, :, 3:] = Pe[:, cs][None, :, :] * W[:, None, :]
        C = Q.T @ Pe @ Q  # q × q
        # tr(T_r P T_sᵀ P) = ⟨L_s, P L_r C⟩ (Frobenius); tr(T_r P T_s P) = tr(E_s E_r) with
        # E_r = Qᵀ P L_r (q × q)
        Y = (PL.reshape(r * ne, q) @ C).reshape(r, ne * q)
        S = L.reshape(r, ne * q) @ Y.T
        E = Q.T @ PL  # r × q × q
        S += E.reshape(r, q * q) @ E.transpose(0, 2, 1).reshape(r, q * q).T
        # Σ_kl σ²(AᵀA)⁻¹_kl (W Φ_k P Φ_lᵀ Wᵀ): Σ_k (Σ_l c_kl W Φ_l) (P Φ_kᵀ Wᵀ)
        cM = ((sig * sig) * AtA_inv) @ M.reshape(3, r * ne)
        S += cM.reshape(3, r, ne).transpose(1, 0, 2).reshape(r, 3 * ne) @ \
            PM.reshape(ne, 3, r).transpose(1, 0, 2).reshape(3 * ne, r)
        return 0.5 * (S + S.T) / (sig * sig)

    def _shared_factor(self, idx: _ActiveIndex, G: np.ndarray, w: np.ndarray
                       ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
        """Q = [Gᵀ | R] of `second_order_covariance` (n_e × q): R's column i the
        misalignment states of active sensor i times σ_s σ_μ (u_ij·w); with it, where each
        sensor's scale-factor state sits and its column in Q (None without scale factors
        and misalignments both)."""
        lay = self.layout
        if not (lay.sd_s > 0 and lay.sd_m > 0):
            return G.T, None
        act = np.asarray(idx.list)
        na = act.size
        Q = np.zeros((G.shape[1], 3 + na))
        Q[:, :3] = G.T
        cols = np.arange(3, 3 + na)
        c0 = lay.i_m.start - 3 + 2 * act
        k = lay.sd_s * lay.sd_m
        Q[c0, cols] = k * (self.est.U0[act] @ w)
        Q[c0 + 1, cols] = k * (self.est.U1[act] @ w)
        return Q, (lay.i_s.start - 3 + act, cols)

    def update(self, lin: Linearisation, *, freeze_errors: bool,
               excluded: tuple[int, ...]) -> None:
        """Parity update (error states), then range update (ω); Joseph form for both."""
        P = self.P
        frozen = self._frozen.get(excluded)
        if frozen is None:
            frozen = self._frozen[excluded] = np.isin(self.layout.owner, list(excluded))
        any_frozen = bool(excluded)
        dx = None
        if not freeze_errors and lin.W.shape[0] and self.layout.N > 3:
            K = lapack.dposv(lin.Sp, lin.Jp @ P)[1].T
            if any_frozen:
                K[frozen] = 0.0
            dx = K @ (lin.W @ lin.innovation)
            # the Joseph form as it stands: expanded on its rank-r structure,
            # P − K Jp P − (K Jp P)ᵀ + K S Kᵀ, it cancels terms of P's size, and its rounding
            # carried into the tests beyond the golden set's tolerances
            A = self._eye - K @ lin.Jp
            P = A @ P @ A.T + K @ lin.Rp @ K.T
            P = 0.5 * (P + P.T)
        At = lin.A.T
        Jr = At @ lin.J
        nu = At @ lin.innovation
        if dx is not None:
            nu = nu - Jr @ dx
        Rr = lin.AtA
        JrP = Jr @ P
        # The range part informs ω only (a Schmidt, consider-state update): what it could
        # say about the errors — a common rotation or scale of all axes, the range part of
        # the biases — is indistinguishable from the body rate itself, and an EKF that
        # linearises at a moving rate would otherwise gain spurious confidence there.
        # So its gain has rows for ω alone, and I − KJ differs from I in those rows only:
        # the Joseph form (I − KJ) P (I − KJ)ᵀ + K R Kᵀ needs just them.
        K3 = lapack.dposv(JrP @ Jr.T + Rr, JrP[:, :3])[1].T
        x = self.x if dx is None else self.x + dx
        x[:3] += K3 @ nu
        self.x = x
        A3 = -K3 @ Jr
        A3[:, :3] += self._eye3
        B = P.copy()
        B[:3] = A3 @ P
        P = B.copy()
        P[:, :3] = B @ A3.T
        P[:3, :3] += K3 @ Rr @ K3.T
        self.P = 0.5 * (P + P.T)
        self.est.refresh(self.x)
        if self.layout.N > 3 and lin.W.shape[0]:  # (three sensors left: no parity, nothing learnt)
            self.unobservable.at_prior(self, lin.active)

    # ------------------------------------------------------------------- uncertainty
    def error_jacobian_basis(self, active: tuple[int, ...]) -> np.ndarray:
        """[Φ_b, Φ_x, Φ_y, Φ_z] (4 × n_a × N−3): ∂m/∂θ = Φ_b + Σ_k ω_k Φ_k, affine in ω.

        Φ_b holds the bias columns (constant); Φ_k the scale-factor and misalignment columns
        at a unit rate about body axis k, at the current estimates."""
        idx = self.index(active)
        na, ne = len(idx.list), self.layout.N - 3
        basis = np.zeros((4, na * ne))
        basis[0] = idx.bias_part.ravel()
        if idx.flat.size:
            basis[1:, idx.flat_errors] = self.est.stack[idx.stack_rows].T
        return basis.reshape(4, na, ne)
