"""The compensation's schedule (DESIGN.md, 'Still starts'): when the start-up calibration
ends, and when the parity design follows the filter's estimates.

Start-up ends once the filter has updated for a window and the compensation error adds at
most CALIBRATED_UNCERTAINTY to the window mean's variance (in units of its noise σ²/k), both
at this epoch's rate and at the fastest rate of the last window: the filter is calibrated
for the motion seen, not just for this epoch's. While calibrating, the design follows the
estimates every other update (they move fast then; a design ten epochs stale raised false
alarms); once calibrated, every window, or as soon as the estimates' moves since the design
could shift the window mean by STALE_DESIGN of its noise σ/√k (a motion that uncovers
errors not observed before).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .decision import HypothesisBank

#: start-up ends when the compensation error adds at most this to the window mean's
#: variance, in units of its noise variance σ²/k (tests then lose at most ~10 % sensitivity)
CALIBRATED_UNCERTAINTY = 0.25
#: the parity design follows the estimates once their moves since it was set could shift the
#: window mean by this much (units of its noise σ/√k); until then the window test is widened
#: by that shift, as if it were variance (at most 0.25 of σ²/k: ~12 % of the MDF)
STALE_DESIGN = 0.5


class Calibration:
    """The start-up phase and the parity design's schedule of one engine.

    Attributes:
        calibrating: the start-up phase is on (only this epoch's own test is fair).
        calibrated_at: (stamp ns, sample) of its end, None before.
        updates: filter updates during the start-up phase.
        design: the estimates (active axes n_a × 3, biases n_a) the design was last set to.
        staleness: `design_staleness` at the last update (0 right after a redesign).
        peak: (|ω|², ω, sample) of the fastest rate of the last window while calibrating.
    """

    def __init__(self, enabled: bool, window: int, sigma: float) -> None:
        self.calibrating = enabled
        self.calibrated_at: tuple[int, int] | None = None
        self.updates = 0
        self.window = window
        self.sigma = sigma
        self.last_redesign = 0
        self.design: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)), np.zeros(0))
        self.rate_scale = 0.0  # a decaying maximum of |ω̂| at the filter's updates
        self.staleness = 0.0
        self.peak: tuple[float, np.ndarray, int] = (0.0, np.zeros(3), 0)

    @property
    def judging(self) -> bool:
        """The first window of updates is over: the tests' decisions count."""
        return self.updates >= self.window

    def track_peak(self, w: np.ndarray, sample: int) -> None:
        """Remember the fastest rate of the last window of epochs (while calibrating)."""
        speed = float(w @ w)
        if speed >= self.peak[0] or sample - self.peak[2] >= self.window:
            self.peak = (speed, w.copy(), sample)

    def after_update(self, stamp_ns: int, sample: int, uncertainty: float,
                     peak_uncertainty: Callable[[np.ndarray], float], A: np.ndarray,
                     b: np.ndarray, rate: np.ndarray, bank: HypothesisBank) -> tuple[bool, bool]:
        """After a filter update with estimates A (axes) and b (biases) of the active set:
        (whether the start-up ends now, whether the parity design is to follow A and b).
        `uncertainty` is the compensation error at this epoch's rate; `peak_uncertainty(ω)`
        the same at ω (only evaluated when the rest would end the start-up)."""
        ended = False
        if self.calibrating:
            self.updates += 1
            if (
                self.updates >= self.window
                and uncertainty <= CALIBRATED_UNCERTAINTY
                and peak_uncertainty(self.peak[1]) <= CALIBRATED_UNCERTAINTY
            ):
                self.calibrating = False
                self.calibrated_at = (stamp_ns, sample)
                ended = True
        if self.calibrating:
            due = sample - self.last_redesign >= 2
        else:
            self.rate_scale = max(math.sqrt(float(rate @ rate)), 0.9 * self.rate_scale)
            self.staleness = self.design_staleness(A, b, bank)
            due = sample - self.last_redesign >= self.window or self.staleness > STALE_DESIGN
        if due:
            self.staleness = 0.0
            self.last_redesign = sample
            self.design = (A, b)
        return ended, due

    def design_staleness(self, A: np.ndarray, b: np.ndarray, bank: HypothesisBank) -> float:
        """A bound on what the estimates' moves since the parity design was last set add to
        the window mean's residual, in units of its noise σ/√k: √k (‖E ΔA‖ |ω| + ‖E Δb‖) / σ
        with E the detection rows of that design (orthonormal, spanning the parity space that
        holds every hypothesis' rows, so it bounds them all to first order). Moves that parity
        cannot see (a common rotation or scale of the axes, biases in their range) do not
        count."""
        A0, b0 = self.design
        if A0.shape != A.shape:
            return np.inf
        E = bank.effective[: bank.dof[0]]
        dA = (E @ (A - A0)).ravel()
        db = E @ (b - b0)
        move = math.sqrt(float(dA @ dA)) * self.rate_scale + math.sqrt(float(db @ db))
        return math.sqrt(self.window) * move / self.sigma
