"""The episode logic (core/episode.py): detect, confirm, report ambiguity, clear, and
isolate an intermittent sensor."""

from __future__ import annotations

from skewed_imu_fdi.core.decision import NO_DECISION, Decision
from skewed_imu_fdi.core.episode import NOTHING, EpisodeManager

ACTIVE = (0, 1, 2, 3, 4, 5)
ISOLATES_2 = Decision(True, ((2,),), (2,))
ISOLATES_4 = Decision(True, ((4,),), (4,))
AMBIGUOUS = Decision(True, ((1,), (3,)), None)


def _manager(**kw: int) -> EpisodeManager:
    args = dict(confirm_epochs=3, glitch_samples=5, ambiguity_epochs=4, clear_epochs=2,
                intermittent_hits=3, intermittent_period=1.0)
    args.update(kw)
    return EpisodeManager(**args)


def test_an_isolation_is_confirmed_after_confirm_epochs_in_a_row() -> None:
    ep = _manager()
    first = ep.update(ISOLATES_2, 10, ACTIVE)
    assert first.detected and first.isolated is None and ep.detected
    assert ep.suspects == {2} and first.suspects_changed
    assert ep.update(ISOLATES_2, 11, ACTIVE).isolated is None
    third = ep.update(ISOLATES_2, 12, ACTIVE)
    assert third.isolated == (2,) and not third.detected
    assert not ep.detected and ep.suspects == frozenset()  # the episode is over


def test_a_change_of_candidate_starts_the_count_again() -> None:
    ep = _manager()
    ep.update(ISOLATES_2, 0, ACTIVE)
    ep.update(ISOLATES_2, 1, ACTIVE)
    assert ep.update(ISOLATES_4, 2, ACTIVE).isolated is None
    ep.update(ISOLATES_4, 3, ACTIVE)
    assert ep.update(ISOLATES_4, 4, ACTIVE).isolated == (4,)


def test_without_the_window_an_isolation_must_outlast_a_glitch() -> None:
    """Seen by the snapshot test alone, an isolation needs glitch_samples + 1 epochs."""
    ep = _manager()
    got = [ep.update(ISOLATES_2, j, ACTIVE, window_alarm=False).isolated for j in range(6)]
    assert got == [None] * 5 + [(2,)]


def test_ambiguity_is_reported_once_after_ambiguity_epochs() -> None:
    ep = _manager()
    got = [ep.update(AMBIGUOUS, 20 + j, ACTIVE).ambiguous for j in range(8)]
    assert got == [None, None, None, (1, 3), None, None, None, None]
    assert ep.suspects == {1, 3}


def test_a_detection_no_hypothesis_explains_suspects_every_active_sensor() -> None:
    ep = _manager()
    act = ep.update(Decision(True, (), None), 0, ACTIVE)
    assert ep.suspects == set(ACTIVE) and act.suspects_changed
    assert not ep.update(Decision(True, (), None), 1, ACTIVE).suspects_changed
    assert [ep.update(Decision(True, (), None), j, ACTIVE).ambiguous for j in (2, 3)] == \
        [None, ACTIVE]


def test_a_detection_clears_after_clear_epochs_quiet() -> None:
    ep = _manager()
    ep.update(ISOLATES_2, 0, ACTIVE)
    assert ep.update(NO_DECISION, 1, ACTIVE) is NOTHING
    assert ep.candidate is None  # a quiet epoch breaks the run of the candidate
    cleared = ep.update(NO_DECISION, 2, ACTIVE)
    assert cleared.cleared and cleared.suspects_changed and not ep.detected
    assert ep.update(NO_DECISION, 3, ACTIVE) is NOTHING  # nothing on: nothing to clear


def test_an_alarm_resets_the_quiet_count() -> None:
    ep = _manager()
    ep.update(AMBIGUOUS, 0, ACTIVE)
    ep.update(NO_DECISION, 1, ACTIVE)
    ep.update(AMBIGUOUS, 2, ACTIVE)
    assert not ep.update(NO_DECISION, 3, ACTIVE).cleared
    assert ep.update(NO_DECISION, 4, ACTIVE).cleared


def test_an_intermittent_sensor_is_isolated_after_hits_within_the_period() -> None:
    ep = _manager()
    s = 10**9
    assert ep.intermittent_hit(ISOLATES_2, 1 * s, False) is NOTHING
    assert ep.intermittent_hit(ISOLATES_2, 3 * s, False) is NOTHING  # the first expired
    assert ep.intermittent_hit(ISOLATES_2, 3 * s + s // 2, False) is NOTHING
    act = ep.intermittent_hit(ISOLATES_2, 4 * s, False)
    assert act.isolated == (2,) and act.detected and not ep.intermittent


def test_intermittent_hits_do_not_isolate_while_calibrating_or_without_a_hypothesis() -> None:
    ep = _manager(intermittent_hits=1)
    assert ep.intermittent_hit(ISOLATES_2, 1, True) is NOTHING
    assert ep.intermittent_hit(Decision(True, ((1,), (2,)), None), 2, False) is NOTHING
    assert ep.intermittent_hit(ISOLATES_2, 3, False).isolated == (2,)


def test_an_intermittent_isolation_during_a_detection_does_not_detect_again() -> None:
    ep = _manager(intermittent_hits=1)
    ep.update(AMBIGUOUS, 0, ACTIVE)
    act = ep.intermittent_hit(ISOLATES_4, 5, False)
    assert act.isolated == (4,) and not act.detected and not ep.detected
