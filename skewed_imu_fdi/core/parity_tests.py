"""The tests stage of the engine: the glitch gate, the sliding window behind it (eq. (10):
the MVT's and GLT's window mean) or the GLR's sums, and what one epoch's tests found
(:class:`Tested`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .decision import NO_DECISION, Decision, HypothesisBank
from .fdi_config import FdiConfig
from .glr import GlrStage
from .window import GlitchGate, SlidingWindow

if TYPE_CHECKING:
    from .compensation_stage import CompensationStage


class Tested(NamedTuple):
    """One epoch's tests: the decision on them and their statistics per hypothesis.

    `window` and `snapshot` are this epoch's (None: no test, as with three sensors left);
    `statistics`, `snapshot_statistics`, `dfi` and `bank` are what the outputs and the
    status show, carried over from the last epoch that had them."""

    decision: Decision
    window: np.ndarray | None
    snapshot: np.ndarray | None
    #: the window test counted (not while calibrating, and once an epoch cleared the gate)
    windowed: bool
    statistics: np.ndarray
    snapshot_statistics: np.ndarray
    #: GLT's isolation functions (empty for the other detectors)
    dfi: np.ndarray
    #: the bank the statistics were computed on
    bank: HypothesisBank
    #: sqrt(1 + k·λ): how much the compensation error widens the window test's MDF
    widening: float

    @classmethod
    def none(cls, bank: HypothesisBank) -> Tested:
        """Before the first test."""
        empty = np.zeros(0)
        return cls(NO_DECISION, None, None, False, empty, empty, empty, bank, 1.0)


class ParityTests:
    """The glitch gate and the window (or the GLR) the tests run on.

    Attributes
    ----------
    window : SlidingWindow
        The last `window` epochs' parity values, rates and readings (MVT, GLT).
    glitch : GlitchGate
        Holds an alarming epoch back from the window until it proves lasting.
    glr : GlrStage or None
        The sequential detector (detector glr).
    """

    def __init__(self, config: FdiConfig, rows: int) -> None:
        n = config.geometry.n
        det = config.detection
        self.window = SlidingWindow(det.window, n, rows)
        self.glitch = GlitchGate(config.isolation.glitch_samples if det.window > 1 else 0)
        self.glr = None if det.detector != "glr" else GlrStage(
            n, det.glr_window, det.glr_arl0 or 1.0 / det.false_alarm_probability)

    def clear(self) -> None:
        """Forget every epoch (a gap, a new time base, the end of the calibration)."""
        self.window.clear()
        self.glitch.clear()
        if self.glr is not None:
            self.glr.clear()

    def reproject(self, bank: HypothesisBank, offset: np.ndarray | None) -> None:
        """The held epochs' parity values with `bank`'s design, from the readings less
        `offset` (the bias estimates)."""
        self.window.reproject(bank, offset)
        self.glitch.reproject(bank, offset)

    def design_glr(self, bank: HypothesisBank, offset: np.ndarray | None) -> None:
        """The GLR stage on `bank` (its sums recomputed with the estimates)."""
        if self.glr is not None:
            self.glr.design(bank, offset)

    @property
    def held(self) -> int:
        """The epochs the test statistic is on (the window's, or the GLR's sums')."""
        glr = self.glr
        if glr is None:
            return self.window.count
        return glr.detector.count if glr.detector.directions.size else 0

    def window_test(self, bank: HypothesisBank, m: np.ndarray, z: np.ndarray, sigma: float,
                    released: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]],
                    glr_uncertainty: float | None, sample: int,
                    widening: CompensationStage | None
                    ) -> tuple[int, np.ndarray | None, np.ndarray | None, float | np.ndarray]:
        """The window's test after this epoch (readings m, parity z): the epochs the gate
        `released` join the window and every hypothesis is tested on its mean, widened by
        the compensation error at the window-mean rate (`widening.mean_uncertainty`;
        None: not widened); with the GLR, this epoch
        joins its sums (`glr_uncertainty` its λ, None without compensation). (k, the mean,
        the statistics, λ); k = 0 while no epoch has cleared the gate."""
        if self.glr is not None:
            return self.glr.test(bank, m, z, sigma, glr_uncertainty, sample,
                                 self.glitch.dropped)
        for m0, z0, w0 in released:
            self.window.push(m0, z0, w0)
        k = self.window.count
        if not k:
            return 0, None, None, 0.0
        zbar = self.window.mean()
        unc_w = 0.0 if widening is None else \
            widening.mean_uncertainty(self.window.mean_rate(), k, 1, bank)
        return k, zbar, bank.statistics(zbar, k, sigma, unc_w), unc_w
