"""Fault management: the decision on each epoch's tests (`decision.decide_epoch`, GLT or
MVT, eqs. (8)–(15), or the GLR's) and what it calls for: the detection episode
(`episode`), the consistent-sets isolation test (`set_isolation`), the exclusion of
isolated sensors with the parity design of the rest (`redundancy`), the readmission of
repaired ones, and the events that say so."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .compensation_stage import Compensation, CompensationStage
from .decision import NO_DECISION, QUIET, Decision, decide_epoch, decide_glr_epoch
from .episode import NOTHING, EpisodeAction, EpisodeManager
from .fdi_config import FdiConfig
from .noise import NoiseMonitor
from .parity_tests import ParityTests
from .redundancy import Redundancy
from .results import AMBIGUOUS, DETECTED, ISOLATED, Event
from .set_isolation import SetIsolation

#: a readmitted sensor whose bias is estimated beyond this many times its prior is faulty
PROBATION_BIAS = 5.0


class Epoch(NamedTuple):
    """The epoch being managed: its stamp, its sample and the events it raised so far."""

    stamp_ns: int
    sample: int
    events: list[Event]


class FaultManagement:
    """The episode, the isolation test and the exclusions of one engine.

    Attributes
    ----------
    episode : EpisodeManager
        Detection, confirmation, ambiguity and clearing.
    sets : SetIsolation
        The consistent-sets isolation test of a detection episode.
    events : list of Event
        Every event so far.
    """

    def __init__(self, config: FdiConfig, sets_rule: bool, snapshot: bool,
                 redundancy: Redundancy, compensation: CompensationStage, tests: ParityTests,
                 noise: NoiseMonitor, widens: bool) -> None:
        self._config = config
        self._rule = (sets_rule, snapshot)
        self._redundancy, self._compensation = redundancy, compensation
        self._tests, self._noise = tests, noise
        iso, window = config.isolation, config.detection.window
        self.episode = EpisodeManager(
            confirm_epochs=iso.confirm_epochs, glitch_samples=iso.glitch_samples,
            ambiguity_epochs=iso.ambiguity_epochs or window,
            clear_epochs=iso.clear_epochs or window,
            intermittent_hits=iso.intermittent_hits,
            intermittent_period=iso.intermittent_period)
        self.sets = SetIsolation(iso.isolation_error, config.group_index is None, widens)
        self.events: list[Event] = []

    def mean_uncertainty(self, w: np.ndarray, k: int, slot: int) -> float | np.ndarray:
        """`CompensationStage.mean_uncertainty` on the current bank."""
        return self._compensation.mean_uncertainty(w, k, slot, self._redundancy.bank)

    # ------------------------------------------------------------------------- decisions
    def decide(self, at: Epoch, z: np.ndarray, zbar: np.ndarray, k: int, T: np.ndarray,
               T1: np.ndarray, windowed: bool, comp: Compensation, w: np.ndarray | None
               ) -> tuple[Decision, np.ndarray | None, bool]:
        """The decision on this epoch's tests (`decide_epoch`), then the episode and
        redundancy management it calls for: (the decision, GLT's DFI, whether an isolation
        episode was on)."""
        bank, (sets, snapshot) = self._redundancy.bank, self._rule
        glr, cfg = self._tests.glr, self._config
        if glr is not None:
            state = glr.state
            ed = decide_glr_epoch(bank, alarm=state is not None and state[0] > state[1],
                                  lasting=state is not None and
                                  state[2] > cfg.isolation.glitch_samples,
                                  window=T, snapshot=T1, windowed=windowed,
                                  # the GLR's lag 1 is the test of one epoch: once it runs,
                                  # the whole false-alarm budget (glr_arl0) is its own
                                  snapshot_test=False, sets=sets)
        else:
            ed = decide_epoch(bank, cfg.detection.detector, window=T, snapshot=T1, z_mean=zbar, z=z,
                              k=k, sigma=cfg.model.noise_stddev, windowed=windowed,
                              snapshot_test=snapshot, sets=sets)
        if ed is QUIET and not self.episode.detected:
            return NO_DECISION, ed.dfi, False  # no alarm, no episode (the usual epoch)
        if ed.spike is not None and self._count_intermittent(at, ed.spike):
            return NO_DECISION, ed.dfi, False
        # while compensating, the first window has too little data to judge; after it
        # the tests are widened by the remaining estimate uncertainty
        looked = False
        if comp.filter is None or self._compensation.calibration.judging:
            if sets:
                looked = self._isolate(at, ed.decision.detected, ed.window_alarm,
                                       comp.residuals, w)
            else:
                self.act(at, self.episode.update(ed.decision, at.sample,
                                                 self._redundancy.active, ed.window_alarm))
        return ed.decision, ed.dfi, looked

    def _isolate(self, at: Epoch, detected: bool, window_alarm: bool, r: np.ndarray,
                 w: np.ndarray | None) -> bool:
        """isolation_rule consistent_sets: the episode's isolation test on the residuals r
        (and rate w) of every epoch after the detection, its verdict at the looks, and the
        episode logic and redundancy management it calls for (`EpisodeManager.
        update_sets`); whether an episode is on. The detection epoch itself is left out: the
        detection test chose it for its large parity, so its noise does not follow the
        hypotheses' χ² law."""
        ep, sets, red = self.episode, self.sets, self._redundancy
        if not ep.detected:
            if not detected:
                return False
            sets.start(red.bank, red.active)
        elif sets.test.push(r, w):  # (the first epoch after the detection is a look)
            sets.take_look(red.bank, red.active, self._config.model.noise_stddev,
                           self.mean_uncertainty)
        if sets.test.spent and not sets.verdict.minimal:
            # after an exclusion nothing the episode has left explains the data: a fault
            # beyond it, so a new episode on the reduced array, from this epoch
            ep.reset()
            sets.start(red.bank, red.active, evidence=False)
        elif not detected and (sets.test.detects(red.active) or
                               (not sets.test.spent and sets.evidence.shown)):
            detected = window_alarm = True
        bank = red.bank
        act = ep.update_sets(detected, sets.verdict, at.sample, window_alarm,
                             goes_on=sets.failures_left(bank, sets.verdict.exclude) > 0)
        if act.cleared or (act.isolated is not None and not ep.detected):
            sets.verdict = None
        sets.spend(bank, act)
        self.act(at, act)
        if act.isolated is not None and ep.detected:
            self._reduced_verdict()
        return True

    def _reduced_verdict(self) -> None:
        red = self._redundancy
        self.episode.suspects = self.sets.reduce(red.bank, red.active)
        red.refresh_states(self.episode.suspects)

    def _count_intermittent(self, at: Epoch, d: Decision) -> bool:
        """An epoch whose own test alone names one hypothesis (`EpisodeManager.
        intermittent_hit`); whether that isolated a sensor."""
        # consistent_sets: an isolation within an episode whose verdict suspects more than
        # it names leaves the episode going (the rest of a fault set may still be there)
        sets, bank, ep = self.sets, self._redundancy.bank, self.episode
        going = self._rule[0] and ep.detected and sets.verdict is not None and \
            d.isolated is not None and (bool(sets.verdict.suspects.difference(d.isolated))
                                        or sets.failures_left(bank, d.isolated) > 0)
        act = ep.intermittent_hit(d, at.stamp_ns, self._compensation.calibration.calibrating,
                                  keep_episode=going)
        if going:
            sets.spend(bank, act)
        isolated = self.act(at, act, " (intermittent)")
        if isolated and going:  # consistent_sets: the episode's test goes on without it
            self._reduced_verdict()
        return isolated

    def act(self, at: Epoch, act: EpisodeAction, how: str = "") -> bool:
        """Emit the events of an episode's action and manage the redundancy it calls for;
        whether it isolated a sensor."""
        if act is NOTHING:
            return False
        if act.detected:
            self.emit(at, DETECTED, ())
        if act.isolated is not None:
            isolated = self._redundancy.with_failed_groups(act.isolated)
            if isolated != act.isolated:
                how += " (its group had already lost a sensor)"
            self.emit(at, ISOLATED, isolated)
            self.exclude(at.sample, isolated, f"isolated by {self._config.detection.detector}{how}")
        elif act.ambiguous is not None:
            self.emit(at, AMBIGUOUS, act.ambiguous)
        if act.cleared:
            self._noise.episode_cleared()
        if act.suspects_changed:
            self._redundancy.refresh_states(self.episode.suspects)
        return act.isolated is not None

    def emit(self, at: Epoch, kind: str, sensors: Sequence[int]) -> None:
        ids = self._config.sensor_ids
        ev = Event(at.stamp_ns, at.sample, kind, tuple(ids[i] for i in sorted(sensors)))
        at.events.append(ev)
        self.events.append(ev)

    # ------------------------------------------------------------------------ exclusions
    def exclude(self, sample: int, sensors: tuple[int, ...], reason: str) -> None:
        """Exclude `sensors` (an isolation, a silent or a readmitted faulty sensor, by
        hand): the design of the rest, the tests' held epochs reprojected on it."""
        red, comp = self._redundancy, self._compensation
        self._noise.episode_isolated()
        red.exclude(sensors, reason, sample, comp.axes())
        self._tests.reproject(red.bank, comp.biases())
        self._tests.design_glr(red.bank, comp.biases())

    def exclude_by_hand(self, sample: int, sensors: tuple[int, ...]) -> None:
        """Exclude these active sensors now (maintenance), as an isolation would; an open
        detection ends, as after an isolation (the sensors left are judged afresh)."""
        self.exclude(sample, sensors, "excluded by hand")
        self._compensation.lin = None  # relinearise without them (the filter's set changed)
        if self.episode.detected:
            self.episode.reset()
        self._redundancy.refresh_states(self.episode.suspects)

    def readmit(self, sample: int, sensors: list[int]) -> tuple[str, ...]:
        """Take excluded sensors back, healthy, their filter states restarted at their
        priors and the windows started afresh; their ids."""
        red, comp, tests = self._redundancy, self._compensation, self._tests
        if comp.filter is not None:
            for i in sensors:
                comp.filter.restart_sensor(i)
        ids = red.readmit(sensors, sample, comp.axes(), probation=comp.filter is not None)
        comp.lin = None  # relinearise with the readmitted sensors
        tests.clear()
        tests.reproject(red.bank, comp.biases())  # sized for the new bank
        tests.design_glr(red.bank, comp.biases())
        red.refresh_states(self.episode.suspects)
        return ids

    def watch_probation(self, at: Epoch) -> None:
        """Readmitted sensors on probation (`readmit`): one whose bias the filter now
        estimates at more than PROBATION_BIAS times its prior (bias_stddev, or the bias
        walk's over a second) is still faulty, and is isolated again. A bias within that is
        a replaced gyro's own, and compensated; without a bias prior the tests see it."""
        red, flt = self._redundancy, self._compensation.filter
        sd = 0.0 if flt is None else flt.layout.sd_b
        b = flt.biases() if sd > 0 else None
        for i, until in list(red.probation.items()):
            if i in red.excluded or b is None or at.sample >= until:
                del red.probation[i]
            elif abs(b[i]) > PROBATION_BIAS * sd:
                del red.probation[i]
                self.emit(at, ISOLATED, (i,))
                self.exclude(at.sample, (i,), f"readmitted, still faulty: bias estimated at "
                             f"{abs(b[i]) / sd:.3g} times its prior")
                self._compensation.lin = None
