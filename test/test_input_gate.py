"""The input gate (core/input_gate.py): refused epochs, silent and non-physical readings,
timeouts, dropouts and gyros that never reported."""

from __future__ import annotations

import numpy as np

from skewed_imu_fdi.core.input_gate import (
    ACCEPTED,
    GAP,
    PARTIAL,
    PERIOD_INTERVALS,
    RESTART_EPOCHS,
    InputGate,
)

IDS = ("a", "b", "c", "d")
ALL = [0, 1, 2, 3]
MS = 1_000_000


def _gate(**kw: float) -> InputGate:
    args = dict(max_rate=10.0, max_gap=0.1, missing_timeout=0.05, dropout_span=20)
    args.update(kw)
    return InputGate(IDS, **args)


def test_wrong_length_and_stamps_not_after_the_last_are_refused() -> None:
    g = _gate()
    assert g.admit(MS, np.zeros(3), ALL) == ("3 readings for 4 sensors", "wrong_length")
    assert g.admit(0, np.zeros(4), ALL)[1] == "bad_stamp"
    assert g.admit(-5, np.zeros(4), ALL)[1] == "bad_stamp"
    assert g.admit(MS, np.zeros(4), ALL) == ACCEPTED
    assert g.admit(MS, np.zeros(4), ALL) == ("duplicate stamp", "duplicate_stamp")
    reason, kind = g.admit(MS - 1, np.zeros(4), ALL)
    assert kind == "stamp_backwards" and reason.startswith("stamp 1e-09 s behind the stream")
    assert g.last_stamp_ns == MS  # refusals move nothing


def test_a_step_back_the_next_epoch_follows_is_a_new_time_base() -> None:
    g = _gate()
    assert g.admit(100 * MS, np.zeros(4), ALL) == ACCEPTED
    assert g.admit(40 * MS, np.zeros(4), ALL)[1] == "stamp_backwards"  # alone: an outlier
    assert g.admit(101 * MS, np.zeros(4), ALL) == ACCEPTED and g.take_restart() is None
    for t in (30, 31):  # two late messages in a row are late messages still
        assert g.admit(t * MS, np.zeros(4), ALL)[1] == "stamp_backwards"
    assert g.admit(102 * MS, np.zeros(4), ALL) == ACCEPTED
    for t in range(10, 10 + RESTART_EPOCHS - 1):
        assert g.admit(t * MS, np.zeros(4), ALL)[1] == "stamp_backwards"
    t = 10 + RESTART_EPOCHS - 1
    assert g.admit(t * MS, np.zeros(4), ALL) == ACCEPTED  # in a row: the clock went back
    assert g.take_restart() == (102 * MS, 10 * MS) and g.take_restart() is None
    assert g.restarts == [(102 * MS, 10 * MS)] and g.last_stamp_ns == t * MS and g.gaps == 0


def test_lost_messages_are_counted_from_the_stamps() -> None:
    g = _gate()
    t = MS
    for _ in range(PERIOD_INTERVALS + 1):  # the period is learned first
        assert g.admit(t, np.zeros(4), ALL) == ACCEPTED
        t += 5 * MS
    assert g.losses.period_ns == 5 * MS and g.lost == 0
    for skip in (2, 1, 4):  # 2 lost, 1 lost, 4 lost
        t += skip * 5 * MS
        assert g.admit(t, np.zeros(4), ALL) == ACCEPTED
        t += 5 * MS
    assert g.lost == 7 and 0 < g.loss_share < 0.05
    g.admit(t + 2 * 10**9, np.zeros(4), ALL)  # a gap beyond max_gap is a gap, not losses
    assert g.lost == 7


def test_admit_refuses_takes_or_hands_back_a_partial_epoch() -> None:
    g = _gate()
    assert g.admit(MS, np.zeros(3), [0, 1, 2, 3])[1] == "wrong_length"
    assert g.admit(MS, np.zeros(4), [0, 1, 2, 3]) == ACCEPTED and g.last_stamp_ns == MS
    assert g.admit(MS, np.zeros(4), [0, 1, 2, 3])[1] == "duplicate_stamp"
    assert g.admit(2 * MS, np.full(4, np.nan), [0, 1, 2, 3]) == PARTIAL
    assert g.last_stamp_ns == MS  # a partial epoch is the caller's to take
    # a gap longer than max_gap (0.1 s) whose next epoch follows it: taken, as a gap
    assert g.admit(MS + 2 * 10**8, np.zeros(4), [0, 1, 2, 3])[1] == "stamp_jump"
    assert g.admit(MS + 2 * 10**8 + MS, np.zeros(4), [0, 1, 2, 3]) == GAP and g.gaps == 1


def test_one_jump_ahead_is_kept_out_until_the_next_epoch_follows_it() -> None:
    g = _gate()
    g.accept(MS, [0, 1, 2, 3])
    far = MS + 10**12
    reason, kind = g.admit(far, np.zeros(4), ALL)
    assert kind == "stamp_jump" and "1000 s ahead" in reason
    # the stream goes on where it was: the outlier did not become the time base
    assert g.admit(2 * MS, np.zeros(4), ALL) == ACCEPTED
    # a real jump: the next epoch follows it, and that one is let in (a gap)
    assert g.admit(far, np.zeros(4), ALL)[1] == "stamp_jump"
    assert g.admit(far + MS, np.zeros(4), ALL) == GAP and g.gaps == 1


def test_after_a_pause_on_purpose_the_first_epoch_ahead_is_a_gap() -> None:
    g = _gate()
    g.accept(MS, ALL)
    g.resume()  # a lifecycle node deactivated for 13 s, then activated
    assert g.admit(MS + 13 * 10**9, np.zeros(4), ALL) == GAP and g.gaps == 1
    # once only: a later outlier is held out as before
    assert g.admit(MS + 14 * 10**9, np.zeros(4), ALL)[1] == "stamp_jump"


def test_nan_inf_and_non_physical_readings_are_not_usable_and_counted_apart() -> None:
    g = _gate()
    assert g.admit(MS, np.array([1.0, -9.9, 0.0, 10.0]), [0, 1, 2, 3]) == ACCEPTED
    m = np.array([np.nan, np.inf, 11.0, 0.0])
    assert g.admit(2 * MS, m, [0, 1, 2, 3]) == PARTIAL
    assert g.admit(3 * MS, m, [3]) == ACCEPTED  # only the active gyros count
    assert g.silent(m, [0, 1, 2, 3]) == [0, 1, 2]
    assert g.nonphysical == {"c": 1}
    g.accept_partial(MS, [0, 1, 2], [0, 1, 2, 3])
    assert g.missing == {"a": 1, "b": 1, "c": 1}


def test_a_gyro_silent_for_missing_timeout_is_stale_once() -> None:
    g = _gate()
    g.accept(MS, [0, 1, 2, 3])
    for j in range(2, 60):
        g.accept_partial(j * MS, [1], [0, 1, 2, 3])
        stale, secs, never = g.stale(j * MS)
        if stale:
            break
    assert stale == (1,) and j == 52 and abs(secs - 0.05) < 1e-12 and not never
    assert g.stale((j + 1) * MS) == ((), 0.0, False)  # forgotten once named


def test_a_reading_resets_the_timeout() -> None:
    g = _gate()
    for j in range(1, 200):
        if j % 40:
            g.accept_partial(j * MS, [2], [0, 1, 2, 3])
        else:
            g.accept(j * MS, [0, 1, 2, 3])
        assert g.stale(j * MS)[0] == ()


def test_a_gyro_that_never_reported_is_named() -> None:
    g = _gate()
    assert g.never_reported == list(IDS)
    for j in range(1, 60):
        g.accept_partial(j * MS, [3], [0, 1, 2, 3])
        stale, _secs, never = g.stale(j * MS)
        if stale:
            break
    assert stale == (3,) and never and g.never_reported == ["d"]
    g.accept((j + 1) * MS, [0, 1, 2, 3])
    assert g.never_reported == [] and g.all_reported


def _drop(g: InputGate, silent_when: object, epochs: int) -> tuple[tuple[int, ...], int, int]:
    got: tuple[tuple[int, ...], int] = ((), 0)
    for j in range(1, epochs):
        silent = [0] if silent_when(j) else []
        if silent:
            g.accept_partial(j * MS, silent, [0, 1, 2, 3])
        else:
            g.accept(j * MS, [0, 1, 2, 3])
        got = g.dropping_out(silent, j, j * MS, [0, 1, 2, 3])
        if got[0]:
            return (*got, j)
    return (*got, epochs)


def test_a_gyro_that_keeps_dropping_out_is_named_with_its_count() -> None:
    """Silent two epochs in three: the timeout never runs out, but it is too rarely there.
    Named at the 11th silent epoch of the last 20 (more than half)."""
    g = _gate(missing_timeout=0.01)
    assert _drop(g, lambda j: j % 3, 100) == ((0,), 11, 16)


def test_a_gyro_silent_half_of_the_time_is_not_dropping_out() -> None:
    g = _gate(missing_timeout=0.01)
    assert _drop(g, lambda j: j % 2, 1000) == ((), 0, 1000)


def test_an_excluded_gyro_does_not_count_as_dropping_out() -> None:
    g = _gate(missing_timeout=0.0, dropout_span=2)
    assert g.dropping_out([1], 0, MS, [0, 2, 3]) == ((), 0)
    assert g.dropping_out([1], 1, 2 * MS, [0, 1, 2, 3]) == ((), 0)
    assert g.dropping_out([1], 2, 3 * MS, [0, 1, 2, 3]) == ((1,), 2)
