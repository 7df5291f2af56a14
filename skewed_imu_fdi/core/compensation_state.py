"""The compensation filter's state (paper section 4, eq. (17)): where each state sits in
x and what it is scaled by (:class:`StateLayout`), and the physical estimates of every
sensor at the current x (:class:`SensorEstimates`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class StateLayout:
    """The state x = [ω, s, μ, b] (N = 3 + n_s + 2 n_μ + n_b): a group whose prior σ is 0
    is left out (known to be zero; its n_s, n_μ or n_b is then 0, else n), every state in
    units of its prior σ, a bias with no initial prior but a random walk scaled by its walk
    over one second.

    Attributes
    ----------
    n, N : int
        The sensors and the states.
    i_s, i_m, i_b : slice
        The scale factors', misalignments' (row by row) and biases' places in x.
    sd_s, sd_m, sd_b : float
        The σ each group is scaled by (0: the group is left out).
    bias_random_walk, q_b : float
        The biases' walk (rad/s/√s) and each scaled bias variance's growth per second.
    owner : ndarray (N,)
        The sensor each state belongs to, −1 for ω (excluded sensors' states are frozen).
    bias_diag : ndarray
        The biases' indices in x (their diagonal of P).
    P0 : ndarray (N,)
        The prior variances (the diagonal of the initial P).
    """

    n: int
    N: int
    i_s: slice
    i_m: slice
    i_b: slice
    sd_s: float
    sd_m: float
    sd_b: float
    bias_random_walk: float
    q_b: float
    owner: np.ndarray
    bias_diag: np.ndarray
    P0: np.ndarray

    @classmethod
    def build(cls, n: int, *, scale_factor_stddev: float, misalignment_stddev: float,
              bias_stddev: float, bias_random_walk: float,
              initial_rate_stddev: float) -> StateLayout:
        walk = float(bias_random_walk)
        sd_b = bias_stddev if bias_stddev > 0 else walk
        sizes = [3, n if scale_factor_stddev > 0 else 0, 2 * n if misalignment_stddev > 0
                 else 0, n if sd_b > 0 else 0]
        offs = np.cumsum([0] + sizes)
        i_s, i_m, i_b = (slice(offs[k], offs[k + 1]) for k in (1, 2, 3))
        N = int(offs[4])
        P0 = np.ones(N)
        P0[:3] = initial_rate_stddev**2
        if bias_stddev <= 0 and sd_b > 0:
            P0[i_b] = 0.0  # the biases start known (zero) and then walk
        owner = np.full(N, -1)
        if sizes[1]:
            owner[i_s] = np.arange(n)
        if sizes[2]:
            owner[i_m] = np.repeat(np.arange(n), 2)
        if sizes[3]:
            owner[i_b] = np.arange(n)
        return cls(n, N, i_s, i_m, i_b, scale_factor_stddev, misalignment_stddev, sd_b, walk,
                   (walk / sd_b) ** 2 if sd_b > 0 else 0.0, owner,
                   np.arange(i_b.start, i_b.stop), P0)


class SensorEstimates:
    """The physical estimates of all n sensors at the filter's x: scale factors s,
    misalignments μ, biases b, the estimated axes Ht = H + μ_1 u_1 + μ_2 u_2 and the
    effective axes A = (1 + s) Ht of eq. (16), and ∂m/∂θ per unit rate (`stack`, rows
    [s; μ1; μ2]: (Ht·ω) σ_s, (1+s)(u1·ω) σ_μ, (1+s)(u2·ω) σ_μ)."""

    __slots__ = ("H", "U0", "U1", "layout", "s", "mu", "b", "s1", "Ht", "A", "stack")

    def __init__(self, H: np.ndarray, U: np.ndarray, layout: StateLayout) -> None:
        self.H, self.layout = H, layout
        self.U0, self.U1 = U[:, 0].copy(), U[:, 1].copy()
        self.stack = np.zeros((3 * layout.n, 3))

    def refresh(self, x: np.ndarray) -> None:
        """The estimates at x (after the state changed)."""
        lay, n = self.layout, self.layout.n
        self.s = x[lay.i_s] * lay.sd_s if lay.sd_s > 0 else np.zeros(n)
        self.mu = (x[lay.i_m] * lay.sd_m).reshape(n, 2) if lay.sd_m > 0 else np.zeros((n, 2))
        self.b = x[lay.i_b] * lay.sd_b if lay.sd_b > 0 else np.zeros(n)
        self.s1 = 1.0 + self.s
        self.Ht = self.H + self.mu[:, :1] * self.U0 + self.mu[:, 1:] * self.U1
        self.A = self.s1[:, None] * self.Ht
        st = self.stack
        np.multiply(self.Ht, lay.sd_s, out=st[:n])
        sm = (self.s1 * lay.sd_m)[:, None]
        np.multiply(sm, self.U0, out=st[n:2 * n])
        np.multiply(sm, self.U1, out=st[2 * n:])
