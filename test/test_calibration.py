"""The compensation's schedule (core/calibration.py): the end of the start-up calibration
and when the parity design follows the estimates."""

from __future__ import annotations

import numpy as np

from skewed_imu_fdi.core.calibration import CALIBRATED_UNCERTAINTY, STALE_DESIGN, Calibration
from skewed_imu_fdi.core.decision import HypothesisBank
from skewed_imu_fdi.core.geometry import dodecahedron6

SIGMA = 1e-3
K = 10


def _bank() -> tuple[HypothesisBank, np.ndarray]:
    _, H = dodecahedron6()
    return HypothesisBank(H, tuple(range(6)), max_faults=1, false_alarm_probability=1e-3,
                          isolation_probability=1e-3), H


def _update(cal: Calibration, sample: int, unc: float, peak: float, A: np.ndarray,
            b: np.ndarray, bank: HypothesisBank, rate: np.ndarray | None = None,
            asked: list | None = None) -> tuple[bool, bool]:
    def peak_uncertainty(w: np.ndarray) -> float:
        if asked is not None:
            asked.append(sample)
        return peak

    return cal.after_update(10**6 * sample, sample, unc, peak_uncertainty, A, b,
                            np.zeros(3) if rate is None else rate, bank)


def test_start_up_ends_after_a_window_of_updates_at_a_small_enough_error() -> None:
    bank, H = _bank()
    cal = Calibration(True, K, SIGMA)
    b = np.zeros(6)
    asked: list[int] = []
    got = [_update(cal, j, 0.1, 0.1, H, b, bank, asked=asked)[0] for j in range(1, 15)]
    assert got.index(True) == K - 1 and sum(got) == 1
    assert not cal.calibrating and cal.calibrated_at == (10**6 * K, K) and cal.judging
    assert asked == [K]  # the peak's error is only evaluated when the rest would end it


def test_start_up_waits_for_the_error_at_the_fastest_rate_seen() -> None:
    bank, H = _bank()
    cal = Calibration(True, K, SIGMA)
    for j in range(1, 3 * K):
        ended, _ = _update(cal, j, 0.1, 2 * CALIBRATED_UNCERTAINTY, H, np.zeros(6), bank)
        assert not ended
    assert cal.calibrating and cal.judging  # decisions count, the tests stay snapshot-only
    assert _update(cal, 3 * K, 0.1, 0.1, H, np.zeros(6), bank)[0]


def test_the_peak_is_the_fastest_rate_of_the_last_window() -> None:
    cal = Calibration(True, K, SIGMA)
    cal.track_peak(np.array([3.0, 0, 0]), 0)
    for j in range(1, K):
        cal.track_peak(np.array([1.0, 0, 0]), j)
    assert cal.peak[1][0] == 3.0
    cal.track_peak(np.array([1.0, 0, 0]), K)  # the fast epoch has left the window
    assert cal.peak[1][0] == 1.0 and cal.peak[2] == K


def test_the_design_follows_every_other_update_while_calibrating() -> None:
    bank, H = _bank()
    cal = Calibration(True, K, SIGMA)
    due = [_update(cal, j, 10.0, 10.0, H, np.zeros(6), bank)[1] for j in range(1, 9)]
    assert due == [False, True, False, True, False, True, False, True]


def test_once_calibrated_the_design_follows_every_window_or_when_stale() -> None:
    bank, H = _bank()
    cal = Calibration(False, K, SIGMA)
    b = np.zeros(6)
    assert _update(cal, 1, 0.0, 0.0, H, b, bank)[1]  # no design yet: infinitely stale
    due = [_update(cal, j, 0.0, 0.0, H, b, bank)[1] for j in range(2, 2 + K)]
    assert due == [False] * (K - 1) + [True]  # unchanged estimates: once a window
    # a bias move the parity sees, large enough to shift the window mean by > STALE_DESIGN
    E = bank.effective[: bank.dof[0]]
    step = 2 * STALE_DESIGN * SIGMA / np.sqrt(K)
    b_moved = E[0] * step  # E's rows are orthonormal: E b_moved has the norm `step`
    ended, due = _update(cal, 2 + K, 0.0, 0.0, H, b_moved, bank)
    assert not ended and due and cal.staleness == 0.0


def test_moves_parity_cannot_see_do_not_make_the_design_stale() -> None:
    bank, H = _bank()
    cal = Calibration(False, K, SIGMA)
    _update(cal, 1, 0.0, 0.0, H, np.zeros(6), bank)
    # a common scale of every axis and biases in the range of H are a rate, not an error
    assert cal.design_staleness(H * 1.01, H @ np.array([1.0, 2.0, 3.0]), bank) < 1e-9
    assert cal.design_staleness(H[:5], np.zeros(5), bank) == np.inf  # another active set
