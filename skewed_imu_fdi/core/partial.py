"""The engine's partial epochs (DESIGN.md, 'Bad input'): an epoch with some active gyros
silent (missing, NaN, infinite) or non-physical skips the tests and the compensation
filter, whose window and estimates need every active gyro; what the gyros that did report
still allow is here: their own snapshot detection test, so that a fault of another gyro
does not pass into the rate, and the rate through them.
"""

from __future__ import annotations

import numpy as np

from .compensation import CompensationFilter
from .compensation_error import CompensationError
from .decision import HypothesisBank
from .reconfiguration import rate_through


class ReportingSets:
    """Parity banks of the sets of gyros that reported (built once per set), their test,
    and the rate through them.

    Attributes:
        alarms: epochs whose reporting gyros' own test rejected (no rate was given).
    """

    def __init__(self, H: np.ndarray, sigma: float, *, false_alarm_probability: float,
                 parity_design: str, misalignment_stddev: float,
                 scale_factor_stddev: float) -> None:
        self.H = H
        self.sigma = sigma
        self._bank_args = dict(max_faults=0, false_alarm_probability=false_alarm_probability,
                               isolation_probability=0.0, parity_design=parity_design,
                               misalignment_stddev=misalignment_stddev,
                               scale_factor_stddev=scale_factor_stddev)
        self._banks: dict[tuple[int, ...], HypothesisBank] = {}
        self.alarms = 0

    def bank(self, reporting: tuple[int, ...]) -> HypothesisBank:
        bank = self._banks.get(reporting)
        if bank is None:
            bank = self._banks[reporting] = HypothesisBank(self.H, reporting, **self._bank_args)
        return bank

    def disagree(self, reporting: tuple[int, ...], r: np.ndarray, uncertainty: float,
                 axes: np.ndarray | None = None) -> str:
        """The snapshot detection test on the residual readings r of the gyros that
        reported (their own parity space, with their estimated `axes` if compensated),
        widened by `uncertainty`; '' when they agree, else why no rate is given."""
        bank = self.bank(reporting)
        if axes is not None:
            bank.set_effective_axes(axes)
        stat = float(bank.statistics(bank.project(r), 1, self.sigma, uncertainty)[0])
        if stat <= bank.thresholds[0]:
            return ""
        self.alarms += 1
        return (f"; the gyros that reported disagree (test statistic {stat:.4g} > "
                f"{bank.thresholds[0]:.4g}): no rate")

    def rate(self, reporting: tuple[int, ...], m: np.ndarray, flt: CompensationFilter | None,
             errors: CompensationError | None, bias_variance: np.ndarray | None = None
             ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The rate through the reporting gyros (their estimated axes, less their biases)
        and its covariance (noise, what the compensation error adds, and a bias of
        `bias_variance` per gyro, rad²/s², if given); (None, None) when they do not span the
        space."""
        rows = list(reporting)
        A = self.H[rows] if flt is None else flt.effective_axes()[rows]
        y = m[rows] - (0.0 if flt is None else flt.biases()[rows])
        solved = rate_through(A, y, self.sigma)
        if solved is None:
            return None, None
        rate, cov, A_pinv = solved
        if flt is not None and errors is not None:
            GPhi = A_pinv @ flt.error_jacobian(reporting, rate)
            cov = cov + GPhi @ errors.error_covariance(reporting) @ GPhi.T
        if bias_variance is not None:
            cov = cov + (A_pinv * bias_variance) @ A_pinv.T
        return rate, cov
