"""The compensation stage of the engine (section 4): the filter, its schedule and the error
its uncertainty adds to the tests. Per epoch it gives the residual readings and the rate
(:class:`Compensation`); at the filter's epochs it leaves an update pending, which the
engine runs (:meth:`CompensationStage.complete`) once the epoch's rate is out."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .calibration import Calibration
from .compensation import CompensationFilter, Linearisation
from .compensation_error import CompensationError
from .decision import HypothesisBank
from .fdi_config import FdiConfig

#: above this compensation_uncertainty (the detectable fault more than doubled) the filter
#: updates at every epoch again
RELEARN_UNCERTAINTY = 3.0


class Compensation(NamedTuple):
    """What the compensation stage gives the tests and the rate for one epoch."""

    #: None: no filter, or it rests (fewer than 3 sensors)
    filter: CompensationFilter | None
    #: the readings less the estimated biases (n)
    residuals: np.ndarray
    #: the body rate from the active sensors (3)
    rate: np.ndarray | None
    #: a new linearisation at the filter's epochs, else None
    linearisation: Linearisation | None
    #: the compensation error this epoch's test sees (σ²)
    uncertainty: float


class PendingUpdate(NamedTuple):
    """A filter update left for :meth:`CompensationStage.complete`."""

    linearisation: Linearisation
    suspicious: bool  # the errors are not learnt from this epoch
    excluded: tuple[int, ...]  # the set as it was tested
    stamp_ns: int


class Redesign(NamedTuple):
    """What a filter update asks of the tests (`Calibration.after_update`)."""

    ended: bool  # the start-up calibration ended: the windows start afresh
    due: bool  # the parity design follows the estimates: to these axes (active × 3)
    axes: np.ndarray
    biases: np.ndarray  # every sensor's estimated bias


class CompensationStage:
    """The compensation filter, its schedule and its error terms.

    Attributes
    ----------
    filter : CompensationFilter or None
        The nonlinear filter of section 4 (None: compensation off).
    calibration : Calibration
        The start-up phase and the parity design's schedule.
    errors : CompensationError or None
        The error terms of the tests and the rate (slots of `parity_uncertainty`: this
        epoch's test, the window test, the calibration's fastest rate, the isolation
        test, the fault evidence).
    uncertainty : float
        compensation_uncertainty: k·λ at the last filter epoch, which schedules the filter
        and the calibration and is reported.
    lin : Linearisation or None
        The filter's current linearisation (None: relinearise at the next epoch).
    next_update : int
        The sample of the filter's next update.
    pending : PendingUpdate or None
        The update of the last filter epoch, until :meth:`complete`.
    """

    def __init__(self, config: FdiConfig, glr_window: int | None, per_direction: bool) -> None:
        self.filter: CompensationFilter | None = None
        if config.compensation_enabled:
            self.filter = CompensationFilter(
                config.geometry.H,
                noise_stddev=config.model.noise_stddev,
                misalignment_stddev=config.model.misalignment_stddev,
                scale_factor_stddev=config.model.scale_factor_stddev,
                bias_stddev=config.model.bias_stddev,
                bias_random_walk=config.model.bias_random_walk,
                rate_process_noise=config.filtering.rate_process_noise,
            )
        self.calibration = Calibration(self.filter is not None, config.detection.window,
                                       config.model.noise_stddev)
        self.errors = None if self.filter is None else \
            CompensationError(self.filter, config.model.noise_stddev, slots=5)
        self.uncertainty = 0.0
        self.lin: Linearisation | None = None
        self.next_update = 0
        self.pending: PendingUpdate | None = None
        self._window = config.detection.window
        self._period = config.filtering.compensation_period
        self._sigma = config.model.noise_stddev
        self._per_direction = per_direction
        #: the GLR's sums span up to glr_window epochs: its λ as exact as they need
        self.unc_epochs = glr_window or 1

    @property
    def relearning(self) -> bool:
        """Calibrating, or the motion has uncovered errors the filter had not observed (the
        compensation error at this epoch's rate more than doubles the detectable fault): the
        filter updates at every epoch, as while calibrating, to shorten that blind spell."""
        return self.calibration.calibrating or self.uncertainty > RELEARN_UNCERTAINTY

    def biases(self) -> np.ndarray | None:
        """The estimated biases of every sensor (None without a filter)."""
        return None if self.filter is None else self.filter.biases()

    def axes(self) -> np.ndarray | None:
        """The effective axes of every sensor (None without a filter)."""
        return None if self.filter is None else self.filter.effective_axes()

    def compensate(self, stamp_ns: int, m: np.ndarray, active: tuple[int, ...],
                   active_list: list[int], sample: int) -> Compensation:
        """The residual readings, the body rate and the compensation error this epoch's
        test sees, with a new linearisation at the filter's epochs."""
        # below three sensors there is no rate to estimate: the filter rests
        flt = self.filter if len(active) >= 3 else None
        if flt is None:
            r = m if self.filter is None else m - self.filter.biases()
            return Compensation(None, r, None, None, 0.0)
        # biases removed here; the bank's effective matrix removes the axis errors
        r = m - flt.biases()
        lin = None
        if self.lin is None or sample >= self.next_update or self.relearning:
            flt.predict(stamp_ns)
            lin = self.lin = flt.linearise(m, active)
        if self.errors.active != self.lin.active:
            self.errors.refresh(self.lin)  # the first epoch, or the first after an exclusion
        w = self.lin.A_pinv @ r[active_list]
        # the compensation error this epoch's test sees, at this epoch's rate; at the
        # filter's epochs as exact as a window's widening needs, for compensation_uncertainty
        # (k times it), which schedules the filter and the calibration and is reported
        if lin is not None:
            unc = self.errors.parity_uncertainty(w, self._window, 0)
            self.uncertainty = unc * self._window
        else:
            unc = self.errors.parity_uncertainty(w, self.unc_epochs, 0)
        if self.calibration.calibrating:
            self.calibration.track_peak(w, sample)
        return Compensation(flt, r, w, lin, unc)

    def whole_space_suspicious(self, lin: Linearisation, threshold: float | None) -> bool:
        """With parity_dimensions, the tests are blind to the directions left out, but the
        filter learns from all of them: a fault there (a sensor the kept directions barely
        see) would be learnt as its errors, and spread to the others'. So the filter's own
        parity innovation over the whole space, a χ² of n − 3 degrees of freedom, must not
        be suspicious either (its covariance holds the linearisation's second-order term:
        in a steady turn the statistic runs below its χ², so this guard is conservative
        there)."""
        if threshold is None or not lin.W.shape[0]:
            return False
        nu = lin.W @ lin.innovation
        return float(nu @ np.linalg.solve(lin.Sp, nu)) > threshold

    def complete(self, sample: int, active: tuple[int, ...],
                 bank: HypothesisBank) -> Redesign | None:
        """Run the pending filter update (None if there is none): the EKF update, the end
        of calibration and the parity design's schedule, then the error terms of the next
        epochs' tests and rates from the updated estimates."""
        pending = self.pending
        if pending is None:
            return None
        self.pending = None
        lin, suspicious, excluded, stamp_ns = pending
        flt = self.filter
        assert flt is not None
        flt.update(lin, freeze_errors=suspicious, excluded=excluded)
        self.next_update = sample + self._period
        act = list(active)
        A, b = flt.effective_axes()[act], flt.biases()[act]
        ended, due = self.calibration.after_update(stamp_ns, sample, self.uncertainty,
                                                   self.peak_uncertainty, A, b, lin.rate, bank)
        if lin.active != active:
            self.lin = None  # a sensor was excluded: relinearise on the next epoch
        else:
            self.errors.refresh(self.lin)
        return Redesign(ended, due, A, flt.biases())

    def mean_uncertainty(self, w: np.ndarray, k: int, slot: int,
                         bank: HypothesisBank) -> float | np.ndarray:
        """The compensation error's widening of a test on the mean of k epochs whose mean
        rate is w: the error at the mean rate (Φ is affine in ω), with the estimates all of
        its residuals now use, and the design's staleness; per stacked row of `bank` for
        per-direction widening."""
        stale = self.calibration.staleness**2 / k
        if self._per_direction:
            return self.row_uncertainty(w, bank) + stale
        return self.errors.parity_uncertainty(w, k, slot) + stale

    def row_uncertainty(self, w: np.ndarray, bank: HypothesisBank) -> np.ndarray:
        """parity_widening per_direction: each stacked row's error variance at the rate w
        (σ² units): the filter's remaining uncertainty, or without it the error priors."""
        if self.errors is None:
            return bank.prior_row_uncertainty(w, self._sigma)
        return self.errors.row_uncertainty(bank.effective, w)

    def peak_uncertainty(self, w: np.ndarray) -> float:
        """compensation_uncertainty at the rate w (the fastest of the last window)."""
        k = self._window
        return k * self.errors.parity_uncertainty(w, k, 2)

    def reporting_uncertainty(self, A: np.ndarray, r: np.ndarray,
                              active: tuple[int, ...]) -> float:
        """The snapshot test's widening for the gyros that reported (axes A, residuals r):
        the full active set's at their least-squares rate (the reporting set's parity space
        lies inside the active set's, so that bounds it); 0 before a linearisation."""
        if self.lin is None or self.lin.active != active:
            return 0.0
        w = np.linalg.lstsq(A, r, rcond=None)[0]
        return self.errors.parity_uncertainty(w, 1, 0)
