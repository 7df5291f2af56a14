"""The field conditions of tools/field.py: their definitions and the drift arithmetic (the
cases themselves run in the campaign's quick subset, test_campaign.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skewed_imu_fdi.tools import field


def test_the_drift_boundary_arithmetic() -> None:
    """A random walk q tracked from one parity measurement every Δ = 10 epochs at 200 Hz has
    the time constant τ = σ √Δ / q; a ramp r lags by r τ, and the filter stops following it
    once that lag reaches the suspicion level of the window test."""
    b = field.drift_boundary(q=2e-6, sigma=1e-4, rate_hz=200.0, period=10, window=50,
                             share=0.5, suspicion=1e-3)
    assert b["tau_s"] == pytest.approx(1e-4 * math.sqrt(0.05) / 2e-6)
    assert b["tau_s"] == pytest.approx(11.18, abs=0.01)
    assert b["suspicion_lag"] == pytest.approx(3.2905 * 1e-4 / 5.0, rel=1e-3)
    assert b["slowest_ramp"] == pytest.approx(b["suspicion_lag"] / b["tau_s"])
    # the campaign's ramp (5 sigma per second) is far above the boundary
    assert 50 * b["slowest_ramp"] < 5 * 1e-4


def test_field_motions_are_still_then_moving_as_described() -> None:
    still3 = field.MOTIONS["still3"].motion()
    t = np.arange(0.0, 6.0, 0.005)
    w = still3.rate(t)
    assert np.abs(w[t < 3.0]).max() < 1e-4  # the Earth rate only
    assert np.abs(w[(t > 3.5) & (t < 6.0)]).max() > 0.1
    one = field.MOTIONS["one_axis"].motion()
    t = np.arange(0.0, 75.0, 0.005)
    w = one.rate(t)
    assert np.abs(w[t < 60.0, 1:]).max() < 1e-4 and np.abs(w[t < 60.0, 0]).max() > 0.4
    assert np.abs(w[t > 61.0, 1:]).max() > 0.1


def test_the_recorded_motions_come_from_the_real_bags() -> None:
    for name, peak in (("sparkfun", 20.0), ("ardrone", 5.0)):
        m = field.MOTIONS[name]
        w = m.motion().rate(np.arange(0.0, m.duration, 0.005))
        assert np.abs(w).max() > peak, name
        assert m.fault_start < m.duration


def test_quick_and_full_task_lists() -> None:
    quick = field.field_tasks(quick=True)
    full = field.field_tasks(quick=False)
    assert set(quick) < set(full)
    assert {e for _, e, _ in quick} == {"paper", "x10"}
    assert [t for t in quick if t[2] == "drift30"] == [("dodecahedron6", "x10", "drift30")]
    assert {(g, e) for g, e, m in full if m == "drift30"} == {
        (g, "x10") for g in ("dodecahedron6", "cone5", "random7")}
    assert len(full) == 3 * (2 * 5 + 1)


def test_widening_summary() -> None:
    t = np.arange(0.0, 20.0, 0.5)
    w = np.where(t < 10.0, 1.1, np.where(t < 13.0, 2.5, 1.2))
    s = field.widening_summary(t, w, field.MOTIONS["still10"], calibrated=1.0)
    assert s["before_change_max"] == pytest.approx(1.1)
    assert s["after_change_max"] == pytest.approx(2.5)
    assert s["above_1_5_for"] == pytest.approx(2.5)
    assert s["end_median"] == pytest.approx(1.2)
