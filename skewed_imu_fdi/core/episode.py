"""The episode logic between a decision and the redundancy manager: when a detection starts
and ends, when an isolation is confirmed, when ambiguity is reported, which sensors are
suspect, and when a sensor that keeps alarming on single epochs is isolated (intermittent).

It decides and remembers; the engine acts on what it returns (emits the events, excludes
the sensors, refreshes the states), in the order: detected, then isolated or ambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass

from .decision import Decision
from .isolation import Verdict

Hypothesis = tuple[int, ...]


@dataclass(frozen=True, slots=True)
class EpisodeAction:
    """What the engine does after one decision."""

    detected: bool = False  # a detection starts: emit DETECTED
    isolated: Hypothesis | None = None  # exclude these sensors (the episode is over)
    ambiguous: tuple[int, ...] | None = None  # emit AMBIGUOUS naming these sensors
    cleared: bool = False  # the detection has ended without an isolation
    suspects_changed: bool = False  # the suspect sensors changed: refresh the states


NOTHING = EpisodeAction()


class EpisodeManager:
    """One detection episode at a time, from its first alarm to an isolation or a clear.

    Attributes:
        detected: a detection is on (it withholds the rate if so configured).
        detected_since: the sample the detection started at (-1: none).
        candidate: the hypothesis the last decisions isolated, and `candidate_count` how
            many in a row (an isolation is confirmed at `confirm_epochs`).
        suspects: the sensors some hypothesis consistent with the data names.
        intermittent: per hypothesis, the stamps (ns) of the recent epochs whose own test
            alone named it.
    """

    def __init__(self, *, confirm_epochs: int, glitch_samples: int, ambiguity_epochs: int,
                 clear_epochs: int, intermittent_hits: int, intermittent_period: float) -> None:
        self.confirm_epochs = confirm_epochs
        # a burst of up to glitch_samples epochs seen only by the snapshot test is a glitch:
        # an isolation it alone calls for must outlast the burst
        self.confirm_snapshot_only = max(confirm_epochs, glitch_samples + 1)
        self.ambiguity_epochs = ambiguity_epochs
        self.clear_epochs = clear_epochs
        self.intermittent_hits = intermittent_hits
        self._intermittent_period_ns = int(intermittent_period * 1e9)
        self.intermittent: dict[Hypothesis, list[int]] = {}
        self.reset()

    def reset(self) -> None:
        """End the episode (after an isolation or a clear)."""
        self.detected = False
        self.detected_since = -1
        self.candidate: Hypothesis | None = None
        self.candidate_count = 0
        self.ambiguity_reported = False
        self.quiet = 0
        self.suspects: frozenset[int] = frozenset()

    def update(self, d: Decision, sample: int, active: tuple[int, ...],
               window_alarm: bool = True) -> EpisodeAction:
        """The episode after this epoch's decision: detect, confirm an isolation (over
        `confirm_epochs` consecutive epochs naming the same hypothesis), report ambiguity
        (after `ambiguity_epochs` without one), clear (after `clear_epochs` quiet ones)."""
        if not d.detected:
            if not self.detected:
                return NOTHING
            self.quiet += 1
            self.candidate, self.candidate_count = None, 0
            if self.quiet >= self.clear_epochs:
                self.reset()
                return EpisodeAction(cleared=True, suspects_changed=True)
            return NOTHING
        self.quiet = 0
        started = not self.detected
        if started:
            self.detected = True
            self.detected_since = sample
        ambiguous = None
        if d.isolated is not None:
            if d.isolated == self.candidate:
                self.candidate_count += 1
            else:
                self.candidate, self.candidate_count = d.isolated, 1
            needed = self.confirm_epochs if window_alarm else self.confirm_snapshot_only
            if self.candidate_count >= needed:
                isolated = self.candidate
                self.reset()
                return EpisodeAction(detected=started, isolated=isolated, suspects_changed=True)
        else:
            self.candidate, self.candidate_count = None, 0
            if (
                not self.ambiguity_reported
                and sample - self.detected_since + 1 >= self.ambiguity_epochs
                and len(d.consistent) != 1
            ):
                ambiguous = tuple(sorted({i for h in d.consistent for i in h}) or active)
                self.ambiguity_reported = True
        suspects = frozenset(i for h in d.consistent for i in h) or frozenset(active)
        changed = suspects != self.suspects
        self.suspects = suspects
        return EpisodeAction(detected=started, ambiguous=ambiguous, suspects_changed=changed)

    def update_sets(self, detected: bool, v: Verdict, sample: int,
                    window_alarm: bool = True, *, goes_on: bool = False) -> EpisodeAction:
        """The episode under isolation_rule consistent_sets, after this epoch's detection
        test (`detected`, by the window when `window_alarm`) and the isolation test's verdict
        `v`: exclude what every minimal explanation blames once the detection and that
        verdict have held for `confirm_epochs` epochs in a row (more than a glitch lasts when
        only the snapshot test alarms); keep the rest of the suspects in quarantine with the
        episode going on; report ambiguity after `ambiguity_epochs` without an exclusion;
        clear after `clear_epochs` quiet epochs. (Each verdict is safe on its own, its error
        spent over the looks, `isolation`: the confirmation keeps a glitch from excluding.)
        With `goes_on` (the episode can explain more failures than this exclusion takes) it
        continues after an exclusion even with no suspect left, until it clears: the rest
        of a fault set shows on the reduced array with the evidence since the detection."""
        if not self.detected and not detected:
            return NOTHING
        started = not self.detected
        if started:
            self.detected = True
            self.detected_since = sample
        if detected:
            self.quiet = 0
        else:
            self.quiet += 1
            if self.quiet >= self.clear_epochs:
                self.reset()
                return EpisodeAction(cleared=True, suspects_changed=True)
        if v.exclude and detected:
            if v.exclude == self.candidate:
                self.candidate_count += 1
            else:
                self.candidate, self.candidate_count = v.exclude, 1
        else:
            self.candidate, self.candidate_count = None, 0
        needed = self.confirm_epochs if window_alarm else self.confirm_snapshot_only
        if self.candidate is not None and self.candidate_count >= needed:
            left = v.suspects.difference(v.exclude)
            if left or goes_on:  # the episode goes on with the others still suspected
                self.suspects = frozenset(left)
                self.candidate, self.candidate_count = None, 0
            else:
                self.reset()
            return EpisodeAction(detected=started, isolated=v.exclude, suspects_changed=True)
        ambiguous = None
        if not self.ambiguity_reported and v.suspects and \
                sample - self.detected_since + 1 >= self.ambiguity_epochs:
            ambiguous = tuple(sorted(v.suspects))
            self.ambiguity_reported = True
        changed = v.suspects != self.suspects
        self.suspects = v.suspects
        return EpisodeAction(detected=started, ambiguous=ambiguous, suspects_changed=changed)

    def intermittent_hit(self, d: Decision, stamp_ns: int, calibrating: bool, *,
                         keep_episode: bool = False) -> EpisodeAction:
        """An epoch whose own test alone names one hypothesis: a sensor named
        `intermittent_hits` times within `intermittent_period` is isolated even if no window
        ever fills (spikes); a lone glitch never is, nor anything while calibrating. With
        `keep_episode` the episode goes on after the isolation (consistent_sets: the rest of
        a fault set may still be in the array)."""
        if d.isolated is None:
            return NOTHING
        hits = self.intermittent.setdefault(d.isolated, [])
        hits.append(stamp_ns)
        horizon = stamp_ns - self._intermittent_period_ns
        while hits and hits[0] < horizon:
            hits.pop(0)
        if len(hits) < self.intermittent_hits or calibrating:
            return NOTHING
        started = not self.detected
        self.intermittent.clear()
        if keep_episode:
            self.candidate, self.candidate_count = None, 0
        else:
            self.reset()
        return EpisodeAction(detected=started, isolated=d.isolated, suspects_changed=True)
