"""The white-noise σ measured from the data, against the stated `noise_stddev`.

Every test threshold assumes the stated σ; datasheet noise is often off by a factor of two,
and at half the real noise the tests alarm constantly. The detection parity vector of an
epoch, p = V(m − m̂) with orthonormal rows, is V η once the compensation has converged, so
each of its r components is N(0, σ²): the parity residual measures σ directly.

Robust to faults by construction:

* each block of `block` epochs is detrended per component (a least-squares line removed),
  so a bias step or a slow drift adds nothing but the block it starts in;
* the estimate is the median of the last `keep` blocks, so a few bad blocks move nothing;
* blocks that end during a detected fault are held back: dropped if the episode ends in an
  isolation (the fault's own epochs), counted if it clears, or if it lasts `keep` // 2
  blocks without an isolation (constant alarms may be the wrong σ itself);
* epochs whose compensation error is not small against the noise (`max_uncertainty`, in
  units of σ²) do not count, so an uncalibrated filter does not pass for noise.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class NoiseMonitor:
    """Median-of-blocks estimate of σ from the detection parity residual."""

    def __init__(self, stated: float, *, block: int = 200, keep: int = 25, min_blocks: int = 3,
                 tolerance: float = 0.5, max_uncertainty: float = 0.1) -> None:
        self.stated = float(stated)
        self.block = int(block)
        self.min_blocks = int(min_blocks)
        self.tolerance = float(tolerance)
        self.max_uncertainty = float(max_uncertainty)
        self._keep = int(keep)
        self._blocks: deque[float] = deque(maxlen=self._keep)  # σ² per block
        self._pending: list[float] = []
        self._buf = np.zeros((0, 0))
        self._reset_block(0)
        #: the measured σ (rad/s), None until `min_blocks` blocks have counted
        self.measured: float | None = None
        #: `text()` the first time the measured σ differs from the stated one by more than
        #: `tolerance`; then kept (the node or replay prints it once)
        self.warning: str | None = None

    def _reset_block(self, rows: int) -> None:
        self._rows = rows
        self._count = 0
        if rows and self._buf.shape[1] != rows:
            self._buf = np.zeros((self.block, rows))

    def restart_block(self) -> None:
        """The parity basis changed (a sensor was excluded): the current block is dropped."""
        self._reset_block(0)

    def push(self, p: np.ndarray, uncertainty: float, in_episode: bool) -> None:
        """One epoch's detection parity values (orthonormal rows, rad/s)."""
        if uncertainty > self.max_uncertainty or not p.size:
            return
        if p.size != self._rows:
            self._reset_block(p.size)
        self._buf[self._count] = p
        self._count += 1
        if self._count == self.block:
            self._close_block(in_episode)

    def push_many(self, P: np.ndarray, in_episode: bool) -> None:
        """`push` of each row of P (B × r) in turn, every one of them with an uncertainty
        within max_uncertainty (the caller has left out the others)."""
        if not P.size:
            return
        if P.shape[1] != self._rows:
            self._reset_block(P.shape[1])
        at, B = 0, P.shape[0]
        while at < B:
            take = min(self.block - self._count, B - at)
            self._buf[self._count : self._count + take] = P[at : at + take]
            self._count += take
            at += take
            if self._count == self.block:
                self._close_block(in_episode)

    def _close_block(self, in_episode: bool) -> None:
        B = self._count
        tau = np.arange(B) - (B - 1) / 2.0
        X = self._buf
        X = X - X.mean(axis=0)
        slope = (tau @ X) / (tau @ tau)
        resid = X - np.outer(tau, slope)  # each component less its least-squares line
        var = float(np.sum(resid * resid)) / (self._rows * (B - 2))
        self._reset_block(self._rows)
        if in_episode:
            self._pending.append(var)
            if len(self._pending) >= self._keep // 2:
                self.episode_cleared()  # alarms that never isolate anything: count them
        else:
            self._commit([var])

    def episode_cleared(self) -> None:
        """A detection ended without an isolation: its blocks count."""
        self._commit(self._pending)
        self._pending = []

    def episode_isolated(self) -> None:
        """A detection ended in an isolation: its blocks held the fault, drop them."""
        self._pending = []
        self.restart_block()

    def _commit(self, values: list[float]) -> None:
        self._blocks.extend(values)
        if len(self._blocks) >= self.min_blocks:
            self.measured = float(np.sqrt(np.median(np.asarray(self._blocks))))
            if self.warning is None and self.mismatch:
                self.warning = self.text()

    def text(self) -> str:
        """The latest measurement against the stated σ, in words ('' before one)."""
        if self.measured is None:
            return ""
        return (f"measured noise {self.measured:.3g} rad/s is {self.measured / self.stated:.2f} "
                f"x noise_stddev {self.stated:.3g} rad/s: the tests assume noise_stddev (set it "
                "to the measured value)")

    @property
    def mismatch(self) -> bool:
        """The latest measurement differs from the stated σ by more than the tolerance."""
        return self.measured is not None and \
            abs(self.measured / self.stated - 1.0) > self.tolerance
