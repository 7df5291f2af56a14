"""The test window (eq. (10)) and the glitch gate in front of it (core/window.py)."""

from __future__ import annotations

import numpy as np

from skewed_imu_fdi.core.decision import HypothesisBank
from skewed_imu_fdi.core.geometry import dodecahedron6
from skewed_imu_fdi.core.window import GlitchGate, SlidingWindow


def _bank() -> HypothesisBank:
    _, H = dodecahedron6()
    return HypothesisBank(H, tuple(range(6)), max_faults=1, false_alarm_probability=1e-4,
                          isolation_probability=1e-4)


def test_the_window_mean_is_the_mean_of_the_last_k_epochs() -> None:
    rng = np.random.default_rng(1)
    win = SlidingWindow(5, 6, 3)
    zs, ws = rng.normal(size=(23, 3)), rng.normal(size=(23, 3))
    for j in range(23):
        win.push(np.zeros(6), zs[j], ws[j])
        first = max(0, j - 4)
        assert win.count == min(j + 1, 5)
        np.testing.assert_allclose(win.mean(), zs[first: j + 1].mean(axis=0), atol=1e-12)
        np.testing.assert_allclose(win.mean_rate(), ws[first: j + 1].mean(axis=0), atol=1e-12)


def test_the_running_sum_does_not_drift_over_a_long_run() -> None:
    """The running sum is rebuilt every 16 windows, so rounding cannot pile up."""
    rng = np.random.default_rng(2)
    win = SlidingWindow(4, 6, 2)
    z = rng.normal(scale=1e6, size=(10_000, 2))
    for zj in z:
        win.push(np.zeros(6), zj, None)
    np.testing.assert_allclose(win.mean(), z[-4:].mean(axis=0), rtol=0, atol=1e-6)


def test_a_cleared_window_forgets_its_rates() -> None:
    """After the window starts afresh (calibration's end, a gap in the stamps) its mean
    rate, at which the window test's widening is evaluated, is that of the new epochs."""
    win = SlidingWindow(4, 3, 2)
    for _ in range(4):
        win.push(np.zeros(3), np.ones(2), np.array([5.0, 0.0, 0.0]))
    win.clear()
    win.push(np.zeros(3), np.ones(2), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_array_equal(win.mean_rate(), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(win.mean(), [1.0, 1.0])


def test_reproject_recomputes_the_parity_values_from_the_readings_less_the_offset() -> None:
    rng = np.random.default_rng(3)
    bank = _bank()
    win = SlidingWindow(8, 6, bank.n_rows)
    readings = rng.normal(size=(5, 6))
    for r in readings:
        win.push(r, np.full(bank.n_rows, 99.0), None)  # stale values, to be replaced
    offset = rng.normal(size=6)
    win.reproject(bank, offset)
    want = ((readings - offset) @ bank.effective.T).mean(axis=0)
    np.testing.assert_allclose(win.mean(), want, atol=1e-12)


def _through(gate: GlitchGate, alarms: list[bool]) -> list[int]:
    """Push epochs numbered 0.. with the given snapshot alarms: the numbers that leave."""
    out = []
    for j, alarm in enumerate(alarms):
        for r, _z, _w in gate.push(np.array([float(j)]), np.zeros(1), None, alarm):
            out.append(int(r[0]))
    return out


def test_a_short_burst_that_ends_is_left_out_of_the_window_and_counted_once() -> None:
    gate = GlitchGate(3)
    alarms = [False] * 4 + [True] * 2 + [False] * 6
    assert _through(gate, alarms) == [0, 1, 2, 3, 6, 7, 8]
    assert gate.glitches == 1


def test_a_glitch_is_reported_whole_at_the_release_of_its_first_epoch() -> None:
    """`dropped` names the ages of every epoch of the glitch once, when it is found (for a
    detector that saw them at once and must forget them together)."""
    gate = GlitchGate(3)
    seen = []
    for alarm in [False] * 4 + [True] * 2 + [False] * 6:
        gate.push(np.zeros(1), np.zeros(1), None, alarm)
        seen.append(list(gate.dropped))
    assert seen == [[]] * 7 + [[3, 2]] + [[]] * 4


def test_a_burst_longer_than_the_gate_joins_the_window_in_full() -> None:
    gate = GlitchGate(3)
    alarms = [False] * 2 + [True] * 4 + [False] * 5
    assert _through(gate, alarms) == list(range(8))
    assert gate.glitches == 0


def test_a_burst_still_going_when_its_first_epoch_leaves_is_kept() -> None:
    """The gate cannot know a burst will end: epochs of a run not yet over join in full."""
    gate = GlitchGate(2)
    alarms = [True] * 3 + [False] * 3
    assert _through(gate, alarms) == [0, 1, 2, 3]
    assert gate.glitches == 0


def test_a_gate_of_zero_passes_every_epoch_at_once() -> None:
    gate = GlitchGate(0)
    assert _through(gate, [True, False, True]) == [0, 1, 2]


def test_a_cleared_gate_holds_nothing() -> None:
    gate = GlitchGate(3)
    _through(gate, [False, True, False])
    gate.clear()
    assert gate.push(np.zeros(1), np.zeros(1), None, False) == []
    assert len(gate.queue) == 1 and not gate.runs


def test_sums_after_and_push_many_are_pushes_one_by_one() -> None:
    """From an empty, a part-filled and a wrapped window, for fewer and more pushes than
    it holds: the running sums after each push, and the window after all of them."""
    rng = np.random.default_rng(5)
    for held, q in ((0, 3), (2, 4), (4, 12), (9, 2), (13, 30)):
        seq, bulk = SlidingWindow(5, 6, 4), SlidingWindow(5, 6, 4)
        for _ in range(held):
            r, z, w = rng.normal(size=6), rng.normal(size=4), rng.normal(size=3)
            seq.push(r, z, w)
            bulk.push(r, z, w)
        R, Z, W = rng.normal(size=(q, 6)), rng.normal(size=(q, 4)), rng.normal(size=(q, 3))
        Sz, Sw, counts = bulk.sums_after(Z, W)
        Sz2, _, _ = bulk.sums_after(Z, W, columns=2)
        want_z, want_w, want_k = [seq.z_sum.copy()], [seq.w_sum.copy()], [seq.count]
        for u in range(q):
            seq.push(R[u], Z[u], W[u])
            want_z.append(seq.z_sum.copy())
            want_w.append(seq.w_sum.copy())
            want_k.append(seq.count)
        assert np.allclose(Sz, want_z, atol=1e-12) and np.allclose(Sw, want_w, atol=1e-12)
        assert np.allclose(Sz2, np.array(want_z)[:, :2], atol=1e-12)
        assert counts.tolist() == want_k
        bulk.push_many(R, Z, W)
        assert (bulk.count, bulk.pos) == (seq.count, seq.pos)
        assert np.allclose(bulk.mean(), seq.mean(), atol=1e-12)
        assert np.allclose(bulk.mean_rate(), seq.mean_rate(), atol=1e-12)
        assert np.array_equal(bulk.r, seq.r) and np.array_equal(bulk.z, seq.z)


def test_push_quiet_leaves_the_gate_as_pushes_one_by_one() -> None:
    rng = np.random.default_rng(6)
    for held, q in ((0, 2), (3, 1), (3, 5)):
        seq, bulk = GlitchGate(3), GlitchGate(3)
        for _ in range(held):
            r, z = rng.normal(size=6), rng.normal(size=4)
            seq.push(r, z, None, False)
            bulk.push(r, z, None, False)
        assert bulk.quiet
        R, Z = rng.normal(size=(q, 6)), rng.normal(size=(q, 4))
        released = sum(len(seq.push(R[u], Z[u], None, False)) for u in range(q))
        bulk.push_quiet(R, Z, None, released)
        assert bulk.quiet and not bulk.dropped
        assert [h.parity.tolist() for h in bulk.queue] == [h.parity.tolist() for h in seq.queue]
    gate = GlitchGate(3)
    gate.push(np.zeros(6), np.zeros(4), None, True)  # an alarm held
    assert not gate.quiet
