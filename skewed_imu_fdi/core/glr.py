"""Window-limited generalized likelihood ratio (GLR) detection on the parity vector
(Willsky & Jones 1976; Lai 1998; Basseville & Nikiforov 1993, chapters 2 and 7; DESIGN.md,
'Decision tests').

A bias step of unknown size b on sensor j, starting at an unknown epoch τ, moves the
orthonormal parity vector p = E m (noise σ² I) along e_j, the j-th column of E. With the
sums s(τ, t] = Σ_{τ<i≤t} p_i over the last k = t − τ epochs, the log-likelihood ratio of
that fault against no fault, maximised over b, is

    g_j(k) = (u_jᵀ s)² / (2 σ² k (1 + k λ)),   u_j = e_j / ‖e_j‖,

λ the compensation error's parity variance (units of σ²; 0 without compensation: it does
not average out over the k epochs, hence the k λ). The detector alarms when
G(t) = max_j max_k g_j(k) exceeds h. Its delay approaches Lorden's bound ln(ARL₀)/KL, KL =
b² ‖e_j‖² / (2σ²), as ARL₀ grows: the price of not knowing b and τ is the max over k.

k runs over `lag_grid(window)`: every lag up to 64, then steps that double every octave
(relative spacing at most 1/32, so a change between two grid lags loses at most ~3 % of its
statistic) — the max costs O(#lags · n) per epoch, vectorised.

The threshold h is set from the stated mean run length between false alarms ARL₀: the
probability that one hypothesis' statistic exceeds h at a given epoch, q(h), is computed
by propagating the density of a Gaussian random walk S_k through the lag grid, killed at
±√(2hk) at each grid lag (`exceedance`, exact up to the grid's discretisation:
checked against Monte Carlo in the tests); h solves n_h · q(h) = 1/ARL₀, a union bound over
the n_h hypotheses. Alarms come in clumps (a real alarm stays up for several epochs), so
the measured mean run length is longer than 1/(n_h q): the stated ARL₀ is a floor.
"""

from __future__ import annotations

import functools
import math
from collections import deque

import numpy as np

from .decision import HypothesisBank

#: lags up to this are all on the grid; beyond, the step doubles every octave
DENSE_LAGS = 64
#: the grid step of the density propagation of S_k (units of σ)
_DS = 0.02


def lag_grid(window: int) -> np.ndarray:
    """The lags k (1 ≤ k ≤ window) the GLR maximises over, ascending."""
    lags: list[int] = list(range(1, min(window, DENSE_LAGS) + 1))
    k, step = DENSE_LAGS, 2
    while k < window:
        top = min(2 * k, window)
        lags.extend(range(k + step, top + 1, step))
        if lags[-1] != top:
            lags.append(top)
        k, step = top, 2 * step
    return np.array(lags, dtype=np.int64)


@functools.lru_cache(maxsize=256)
def _exceedance(h: float, lags: tuple[int, ...]) -> float:
    # the density of the walk S_k on a grid of step _DS, killed where S_k² > 2hk at each
    # grid lag; the mass killed at each lag is summed (not 1 − the survivors: q is tiny)
    from scipy import signal, stats  # here: half of replay's start-up otherwise, for glr only
    top = math.sqrt(2.0 * h * lags[-1])
    s = np.arange(-math.ceil(top / _DS), math.ceil(top / _DS) + 1) * _DS
    k0 = lags[0]
    f = stats.norm.pdf(s, scale=math.sqrt(k0))
    b = math.sqrt(2.0 * h * k0)
    killed = 2.0 * float(stats.norm.sf(b / math.sqrt(k0)))
    f[np.abs(s) >= b] = 0.0
    for k in lags[1:]:
        sd = math.sqrt(k - k0)
        half = int(math.ceil(8.0 * sd / _DS))
        kern = stats.norm.pdf(np.arange(-half, half + 1) * _DS, scale=sd) * _DS
        f = signal.fftconvolve(f, kern, mode="same")
        b = math.sqrt(2.0 * h * k)
        out = np.abs(s) >= b
        killed += float(f[out].sum()) * _DS
        f[out] = 0.0
        k0 = k
    return killed


def exceedance(h: float, lags: np.ndarray) -> float:
    """q(h) = P(max_{k ∈ lags} S_k² / (2k) > h) for S_k = Σ_{i<k} x_i, x_i ~ N(0, 1): the
    probability that one hypothesis' GLR statistic exceeds h at a given epoch."""
    return _exceedance(float(h), tuple(int(k) for k in lags))


@functools.lru_cache(maxsize=64)
def _threshold(arl0: float, hypotheses: int, lags: tuple[int, ...]) -> float:
    lt = -math.log(arl0 * hypotheses)  # log of the per-hypothesis exceedance wanted
    # log q(h) falls nearly as -h (+ ½ ln h): Newton's first step, then the secant
    h0 = -lt
    q0 = math.log(_exceedance(h0, lags))
    h1 = h0 + (q0 - lt) / (1.0 - 0.5 / h0)
    q1 = math.log(max(_exceedance(h1, lags), 1e-300))
    for _ in range(12):
        if abs(q1 - lt) < 1e-3 or q1 == q0:  # 0.1 % of q: h within 0.001
            break
        h0, q0, h1 = h1, q1, h1 - (q1 - lt) * (h1 - h0) / (q1 - q0)
        q1 = math.log(max(_exceedance(h1, lags), 1e-300))
    return h1


def threshold(arl0: float, hypotheses: int, lags: np.ndarray | tuple[int, ...]) -> float:
    """h with hypotheses · q(h) = 1/arl0: at most one false alarm in arl0 epochs on average
    from the per-epoch exceedances, summed over the hypotheses."""
    if arl0 <= 1.0 or hypotheses < 1:
        raise ValueError(f"arl0 must exceed 1 epoch and hypotheses be >= 1 ({arl0}, "
                         f"{hypotheses})")
    key = lags if isinstance(lags, tuple) else tuple(int(k) for k in lags)
    return _threshold(float(arl0), int(hypotheses), key)


@functools.lru_cache(maxsize=8)
def _lag_rows(window: int) -> np.ndarray:
    W1 = window + 1
    rows = (np.arange(W1)[:, None] - lag_grid(window)[None, :]) % W1
    rows.setflags(write=False)
    return rows


def unit_directions(detection_rows: np.ndarray) -> np.ndarray:
    """u_j = e_j / ‖e_j‖, the columns of the detection parity rows E (r × n_a) made unit (a
    sensor parity cannot see keeps a zero direction: it can never alarm)."""
    norms = np.linalg.norm(detection_rows, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(norms > 1e-12, detection_rows / norms, 0.0)


class GlrDetector:
    """The GLR statistics of one hypothesis bank's parity values over the last `window`
    epochs (the sums s(τ, t] of every grid lag from circular buffers of cumulative sums).

    Shapes (r detection parity rows, d single-sensor directions, R stacked rows of every
    hypothesis, n sensors, W = window):
        directions (r, d)     u_j, the unit parity directions of a fault on each sensor
        _cum_p (d, W+1)       cumulative sums of uᵀ p, one column per epoch (circular;
                              direction-major, so the statistic's operations run along
                              the lags, which is where numpy is fast)
        _cum_z (W+1, R)       cumulative sums of the stacked parity values z (for the means
                              the isolation tests take at the detection's change time)
        _readings (W+1, n)    the raw readings (by the row of their sums), to recompute z
                              with newer estimates or another active set
    """

    def __init__(self, n: int, window: int) -> None:
        self.window = window
        self.lags = lag_grid(window)
        self.lag_key = tuple(int(k) for k in self.lags)  # the threshold's cache key
        self._inv_2k = 1.0 / (2.0 * self.lags.astype(float))
        self._scale: tuple[float, float, np.ndarray] = (math.nan, math.nan, self._inv_2k)
        self.threshold = math.inf
        self.directions = np.zeros((0, 0))
        self._cum_p = np.zeros((0, window + 1))
        self._cum_z = np.zeros((window + 1, 0))
        self._readings = np.zeros((window + 1, n))
        self._kept = np.zeros(window + 1, dtype=bool)  # False: an epoch excised (a glitch)
        self.count = 0  # epochs held, at most window
        self._pos = 0  # the row of _cum_* of the latest epoch
        self._valid = 0  # how many grid lags the epochs held cover
        self._g = np.zeros((0, self.lags.size))  # the statistic's work space, per grid lag

    def design(self, effective: np.ndarray, detection_rows: int, active: list[int],
               threshold: float, offset: np.ndarray | None = None) -> None:
        """Set the parity design (`effective`: the bank's stacked rows over the `active`
        sensors, the first `detection_rows` of them the detection rows) and the threshold,
        and recompute the held epochs' sums with it from their readings less `offset`."""
        self.directions = unit_directions(effective[:detection_rows])
        self.threshold = threshold
        if self._cum_z.shape[1] != effective.shape[0]:
            self._cum_z = np.zeros((self.window + 1, effective.shape[0]))
        d = self.directions.shape[1]
        if self._cum_p.shape[0] != d:
            self._cum_p = np.zeros((d, self.window + 1))
            self._g = np.zeros((d, self.lags.size))
        self.reproject(effective, active, offset)

    def push(self, r: np.ndarray, z: np.ndarray) -> None:
        """Add an epoch: its readings r (n) and stacked parity values z (R)."""
        prev = self._pos
        pos = self._pos = prev + 1 if prev < self.window else 0
        cz, cp = self._cum_z, self._cum_p
        np.add(cz[prev], z, out=cz[pos])
        np.add(cp[:, prev], z[: self.directions.shape[0]] @ self.directions, out=cp[:, pos])
        self._readings[pos] = r
        self._kept[pos] = True
        if self.count < self.window:
            self.count += 1
            self._valid = int(np.searchsorted(self.lags, self.count, side="right"))

    def statistic(self, sigma: float, uncertainty: float) -> tuple[float, int, int]:
        """(G, k, j): the largest g_j(k) over the grid lags the epochs held cover and the
        sensors' directions, its lag and its direction; (0, 0, -1) with no epoch held.
        `uncertainty` is λ, the compensation error's parity variance in units of σ²."""
        v = self._valid
        if not v or not self.directions.size:
            return 0.0, 0, -1
        cum, pos = self._cum_p, self._pos
        g = self._g[:, :v] if v < self.lags.size else self._g
        # the columns the grid lags go back to, from a table shared by every detector of
        # this window (not an attribute: a pickled engine snapshot stays small); into the
        # work space, so that the epoch allocates nothing
        np.take(cum, _lag_rows(self.window)[pos, :v], axis=1, out=g)
        np.subtract(cum[:, pos:pos + 1], g, out=g)
        np.square(g, out=g)
        s = self._scale
        if s[0] != sigma or s[1] != uncertainty:  # λ changes seldom: its running max
            s = self._scale = (sigma, uncertainty, self._inv_2k / (sigma * sigma) / (
                1.0 + self.lags * uncertainty))
        np.multiply(g, s[2][:v], out=g)
        j, i = divmod(int(g.argmax()), v)
        return float(g[j, i]), int(self.lags[i]), j

    def statistics_after(self, z: np.ndarray, lam: np.ndarray, sigma: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What `push` of each row of z (B × R, the readings aside) and then `statistic`
        would give, without pushing: per row G and its lag k (B each), and the cumulative
        sums of uᵀp (d × (count + 1 + B)) and of z ((count + 1 + B) × R), the held ones
        oldest first, for `push_many` and the means (`mean_after`). Equal to the pushes'
        own to rounding; `lam` is each row's λ."""
        B, c = z.shape[0], self.count
        W1 = self.window + 1
        held = (self._pos - np.arange(c, -1, -1)) % W1  # the base, then each epoch held
        r = self.directions.shape[0]
        # the held sums, then each new one the latest plus the epoch (push's own additions)
        cp = np.concatenate([self._cum_p[:, held], (z[:, :r] @ self.directions).T], axis=1)
        np.cumsum(cp[:, c:], axis=1, out=cp[:, c:])
        cz = np.concatenate([self._cum_z[held], z])
        np.cumsum(cz[c:], axis=0, out=cz[c:])
        now = c + 1 + np.arange(B)  # each row's column
        counts = np.minimum(self.window, now)
        valid = self.lags[None, :] <= counts[:, None]  # B × v
        past = np.where(valid, now[:, None] - self.lags[None, :], 0)
        g = cp[:, now][:, :, None] - cp[:, past]  # d × B × v
        np.square(g, out=g)
        g *= self._inv_2k[None, :] / (sigma * sigma) / (1.0 + self.lags[None, :] * lam[:, None])
        g[:, ~valid] = 0.0
        g = np.transpose(g, (1, 0, 2)).reshape(B, -1)  # per row, direction-major as statistic
        best = g.argmax(axis=1)
        G = g[np.arange(B), best]
        return G, self.lags[best % self.lags.size], cp, cz

    def mean_after(self, cz: np.ndarray, k: np.ndarray) -> np.ndarray:
        """`mean(k)` after each of the pushes `statistics_after` gave `cz` for (B × R)."""
        now = self.count + 1 + np.arange(k.size)
        return (cz[now] - cz[now - k]) / k[:, None]

    def push_many(self, r: np.ndarray, cp: np.ndarray, cz: np.ndarray) -> None:
        """Push the first len(r) epochs `statistics_after` computed the sums cp, cz of (their
        readings r)."""
        B, c, W1 = r.shape[0], self.count, self.window + 1
        keep = np.arange(max(0, B - W1), B)  # what the circular buffers hold of them
        rows = (self._pos + 1 + keep) % W1
        self._cum_p[:, rows] = cp[:, c + 1 + keep]
        self._cum_z[rows] = cz[c + 1 + keep]
        self._readings[rows] = r[keep]
        self._kept[rows] = True
        self._pos = int((self._pos + B) % W1)
        if self.count < self.window:
            self.count = min(self.window, c + B)
            self._valid = int(np.searchsorted(self.lags, self.count, side="right"))

    def mean(self, k: int) -> np.ndarray:
        """The mean of the stacked parity values over the last k epochs (1 ≤ k ≤ count)."""
        W1 = self.window + 1
        return (self._cum_z[self._pos] - self._cum_z[(self._pos - k) % W1]) / k

    def excise(self, age: int) -> None:
        """Take out the epoch `age` epochs before the latest (0: the latest): a glitch the
        glitch gate left out of the window. The lags that span it then hold one epoch of
        nothing (a slightly conservative statistic)."""
        if age >= self.count:
            return
        W1 = self.window + 1
        at = (self._pos - age) % W1
        before = (at - 1) % W1
        dz = self._cum_z[at] - self._cum_z[before]
        dp = self._cum_p[:, at] - self._cum_p[:, before]
        rows = (self._pos - np.arange(age + 1)) % W1  # the epoch and every later one
        self._cum_z[rows] -= dz
        self._cum_p[:, rows] -= dp[:, None]
        self._kept[at] = False

    def reproject(self, effective: np.ndarray, active: list[int],
                  offset: np.ndarray | None = None) -> None:
        """Recompute every held epoch's sums with the design `effective` from its readings
        less `offset` (the current bias estimates)."""
        c = self.count
        W1 = self.window + 1
        base = (self._pos - c) % W1
        self._cum_z[base] = 0.0
        self._cum_p[:, base] = 0.0
        if not c:
            return
        rows = (self._pos - np.arange(c - 1, -1, -1)) % W1  # oldest first
        r = self._readings[rows]
        if offset is not None:
            r = r - offset
        z = r[:, active] @ effective.T
        z[~self._kept[rows]] = 0.0
        self._cum_z[rows] = np.cumsum(z, axis=0)
        self._cum_p[:, rows] = np.cumsum(z[:, : self.directions.shape[0]] @ self.directions,
                                         axis=0).T

    def clear(self) -> None:
        """Forget every epoch (a gap in the stamps, the end of the start-up calibration)."""
        self.count = 0
        self._valid = 0
        self._cum_z[self._pos] = 0.0
        self._cum_p[:, self._pos] = 0.0


class GlrStage:
    """The engine's GLR stage: the detector on the current hypothesis bank, its threshold
    for the stated ARL₀, and the λ its sums are widened by.

    Attributes:
        detector: the :class:`GlrDetector`.
        state: this epoch's (statistic G, threshold h, change lag k), None while the GLR
            does not run (the start-up calibration).
    """

    def __init__(self, n: int, window: int, arl0: float) -> None:
        self.detector = GlrDetector(n, window)
        self.window = window
        self.arl0 = arl0
        self.state: tuple[float, float, int] | None = None
        self._peaks: deque[tuple[int, float]] = deque()  # running max of λ: (sample, λ)

    def design(self, bank: HypothesisBank, offset: np.ndarray | None) -> None:
        """The directions and threshold for `bank`, the held sums recomputed from the
        readings less `offset` (the bias estimates)."""
        r = int(bank.dof[0]) if bank.dof.size else 0
        det = self.detector
        h = threshold(self.arl0, bank.n_active, det.lag_key) if r else math.inf
        det.design(bank.effective, r, list(bank.active), h, offset)

    def test(self, bank: HypothesisBank, m: np.ndarray, z: np.ndarray, sigma: float,
             uncertainty: float | None, sample: int, glitch: list[int]
             ) -> tuple[int, np.ndarray | None, np.ndarray | None, float]:
        """This epoch (readings m, stacked parity values z) into the detector, the epochs of
        a glitch the gate found (`glitch`, their ages) excised, its statistic over the change
        times, and every hypothesis' statistic on the mean since its change time. Returns
        (k, that mean, the statistics, λ); `uncertainty` is this epoch's compensation error
        (None without compensation)."""
        det = self.detector
        det.push(m, z)
        for age in glitch:
            det.excise(age)
        lam = self._uncertainty(uncertainty, sample)
        G, k, _ = det.statistic(sigma, lam)
        self.state = (G, det.threshold, k)
        if not k:
            return 0, None, None, lam
        zbar = det.mean(k)
        return k, zbar, bank.statistics(zbar, k, sigma, lam), lam

    def _uncertainty(self, unc: float | None, sample: int) -> float:
        """λ for the sums: the largest compensation error of the last `window` epochs
        (λ_max is convex in ω, so it bounds the error at every segment's mean rate)."""
        if unc is None:
            return 0.0
        peaks = self._peaks
        while peaks and peaks[-1][1] <= unc:
            peaks.pop()
        peaks.append((sample, unc))
        while peaks[0][0] <= sample - self.window:
            peaks.popleft()
        return peaks[0][1]

    def uncertainty_many(self, unc: np.ndarray, samples: np.ndarray, *,
                         commit: bool = False) -> np.ndarray:
        """`_uncertainty` of each of these epochs in turn (λ per epoch); the running max is
        left as it was unless `commit`."""
        peaks = self._peaks
        if not commit:
            self._peaks = deque(peaks)
        try:
            return np.array([self._uncertainty(float(u), int(s))
                             for u, s in zip(unc, samples, strict=True)])
        finally:
            if not commit:
                self._peaks = peaks

    def idle(self) -> None:
        """An epoch the GLR does not run (calibrating)."""
        self.state = None

    def clear(self) -> None:
        """Forget every epoch (a gap, the end of the start-up calibration)."""
        self.detector.clear()
