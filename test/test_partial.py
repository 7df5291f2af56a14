"""Partial epochs (core/partial.py): the test of the gyros that reported and the rate
through them."""

from __future__ import annotations

import numpy as np

from skewed_imu_fdi.core.geometry import dodecahedron6
from skewed_imu_fdi.core.partial import ReportingSets

SIGMA = 1e-3


def _sets() -> tuple[ReportingSets, np.ndarray]:
    _, H = dodecahedron6()
    return ReportingSets(H, SIGMA, false_alarm_probability=1e-6, parity_design="potter",
                         misalignment_stddev=0.0, scale_factor_stddev=0.0), H


def test_the_reporting_gyros_agree_or_say_why_no_rate_is_given() -> None:
    sets, H = _sets()
    rng = np.random.default_rng(21)
    reporting = (0, 1, 2, 4, 5)  # gyro_4 silent
    w = np.array([0.2, -0.1, 0.4])
    m = H @ w + rng.normal(scale=SIGMA, size=6)
    assert sets.disagree(reporting, m[list(reporting)], 0.0) == ""
    m[5] += 50 * SIGMA  # a fault on a gyro that did report
    why = sets.disagree(reporting, m[list(reporting)], 0.0)
    assert why.startswith("; the gyros that reported disagree (test statistic ")
    assert why.endswith("): no rate") and sets.alarms == 1
    # the compensation error widens the test: at a large enough one the fault is noise
    assert sets.disagree(reporting, m[list(reporting)], 1e6) == "" and sets.alarms == 1
    assert sets.bank(reporting) is sets.bank(reporting)  # built once per set


def test_the_rate_through_the_reporting_gyros_is_least_squares() -> None:
    sets, H = _sets()
    rng = np.random.default_rng(22)
    reporting = (0, 2, 3, 5)
    w = np.array([1.0, 0.5, -0.3])
    m = H @ w + rng.normal(scale=SIGMA, size=6)
    rate, cov = sets.rate(reporting, m, None, None)
    A = H[list(reporting)]
    np.testing.assert_allclose(rate, np.linalg.lstsq(A, m[list(reporting)], rcond=None)[0],
                               atol=1e-12)
    np.testing.assert_allclose(cov, SIGMA**2 * np.linalg.inv(A.T @ A), rtol=1e-12)


def test_reporting_gyros_that_do_not_span_the_space_give_no_rate() -> None:
    H = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0], [1.0, -1.0, 0], [0, 0, 1.0]])
    sets = ReportingSets(H, SIGMA, false_alarm_probability=1e-6, parity_design="potter",
                         misalignment_stddev=0.0, scale_factor_stddev=0.0)
    assert sets.rate((0, 1, 2, 3), np.zeros(5), None, None) == (None, None)
