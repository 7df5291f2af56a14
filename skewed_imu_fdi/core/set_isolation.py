"""The episode state of isolation_rule consistent_sets (docs/isolation.md): the sequential
isolation test on the mean since the detection (`isolation.IsolationTest`), the "no fault"
evidence of the epochs the glitch gate released (`isolation.FaultEvidence`), the verdict of
their looks, and the rate through the sensors no explanation blames."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from .compensation import CompensationFilter
from .compensation_error import CompensationError
from .decision import HypothesisBank
from .episode import EpisodeAction
from .isolation import FaultEvidence, IsolationTest, Verdict
from .partial import ReportingSets
from .results import IsolationLook

#: the compensation error's widening of a test on the mean of k epochs at mean rate w,
#: in a slot of `CompensationError.parity_uncertainty`
Widening = Callable[[np.ndarray, int, int], "float | np.ndarray"]


class SetIsolation:
    """One detection episode's isolation test, evidence and verdict.

    Attributes
    ----------
    test : IsolationTest
        Every hypothesis' sequential test on the mean since the detection.
    evidence : FaultEvidence
        The "no fault" test on the released epochs since the detection.
    verdict : Verdict or None
        The minimal consistent hypotheses, what they exclude and suspect (None outside
        an episode).
    look : IsolationLook or None
        The test's last look of the episode.
    rate_from : tuple of int
        The sensors the last rate during a detection came from.
    """

    def __init__(self, isolation_error: float, counts_failures: bool, widens: bool) -> None:
        self.test = IsolationTest(isolation_error)
        self.evidence = FaultEvidence(isolation_error)
        self.verdict: Verdict | None = None
        self.look: IsolationLook | None = None
        self.rate_from: tuple[int, ...] = ()
        #: per sensor outside the suspects, the variance (σ²) of a fault it may still carry
        self._hidden: dict[int, float] = {}
        # an episode counts its failures (IsolationTest.spend) on arrays of single gyros; an
        # IMU array's group, once one axis is out, loses the rest with it (its own rule)
        self._counts_failures = counts_failures
        self._widens = widens  # a compensation filter or per-direction widening

    def scope(self, bank: HypothesisBank) -> np.ndarray:
        """The hypotheses the episode weighs: the bank's scope, with the failures its
        exclusions spent taken off (`IsolationTest.scope`)."""
        return self.test.scope(bank.events, bank.scope)

    def start(self, bank: HypothesisBank, active: tuple[int, ...], *,
              evidence: bool = True) -> None:
        """A new episode on `bank` (before any look every explanation in scope holds);
        with `evidence`, the fault evidence starts afresh too."""
        self.test.reset(int(bank.events[bank.scope].max(initial=0)))
        if evidence:
            self.evidence.reset()
            self.evidence.bank = bank
        self.verdict = self.test.verdict(bank.hypotheses, self.scope(bank), active)
        self._hidden, self.look = {}, None

    def failures(self, bank: HypothesisBank, sensors: Sequence[int]) -> int:
        """The failures (groups) a set of active sensors takes."""
        i = bank.index.get(tuple(sorted(sensors)))
        return len(sensors) if i is None else int(bank.events[i])

    def failures_left(self, bank: HypothesisBank, exclude: Sequence[int]) -> int:
        """The failures the episode could still explain after excluding `exclude`."""
        if not exclude or not self._counts_failures:
            return 0
        return self.test.failures - self.failures(bank, exclude)

    def spend(self, bank: HypothesisBank, act: EpisodeAction) -> None:
        """An exclusion within the episode spends the failures it removed (on `bank`, the
        one before the exclusion)."""
        if act.isolated is not None and self._counts_failures:
            self.test.spend(self.failures(bank, act.isolated))

    def reduce(self, bank: HypothesisBank, active: tuple[int, ...]) -> frozenset[int]:
        """After an exclusion the episode goes on: the verdict of its rejections so far on
        the reduced bank; the suspects it leaves."""
        self.verdict = self.test.verdict(bank.hypotheses, self.scope(bank), active)
        self._hidden = {}  # (no rate until the next look bounds the sensors left)
        return self.verdict.suspects

    def _widening(self, w_mean: np.ndarray | None, k: int, slot: int,
                  widening: Widening) -> float | np.ndarray:
        return 0.0 if w_mean is None or not self._widens else widening(w_mean, k, slot)

    def weigh(self, released: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]],
              samples: list[int], since: int, bank: HypothesisBank, sigma: float,
              widening: Widening) -> None:
        """In an episode before its first exclusion: the epochs the glitch gate released
        after the detection (sample `since`), into the "no fault" test on their mean,
        widened as the isolation test's looks are."""
        ev = self.evidence
        if ev.bank is not bank:  # the parity of another bank: the evidence starts again
            ev.reset()
            ev.bank = bank
        for (_, z0, w0), s0 in zip(released, samples, strict=True):
            if s0 <= since or not ev.push(z0, w0):
                continue
            k = ev.samples
            unc = self._widening(ev.mean_rate(), k, 4, widening)
            T = bank.statistics(ev.mean(), k, sigma, unc)
            ev.look(float(T[0]), int(bank.dof[0]), bank.threshold_scale)

    def take_look(self, bank: HypothesisBank, active: tuple[int, ...], sigma: float,
                  widening: Widening) -> None:
        """A look of the isolation test: every hypothesis' statistic on the mean since the
        detection, widened by the compensation error at its mean rate; the rejections, the
        verdict, and the bias the sensors outside the suspects may still carry."""
        iso = self.test
        k = iso.samples
        unc = self._widening(iso.mean_rate(), k, 3, widening)
        T = bank.statistics(bank.project(iso.mean()[list(active)]), k, sigma, unc)
        iso.look(bank.hypotheses, bank.dof, T, active, bank.threshold_scale)
        scope = self.scope(bank)
        self.verdict = iso.verdict(bank.hypotheses, scope, active)
        self._hidden = iso.hidden_variance(self.verdict, bank.hypotheses, bank.dof,
                                           bank.column_shares(), active, unc,
                                           bank.threshold_scale)
        self.look = IsolationLook(T, iso.thresholds(bank.dof, bank.threshold_scale),
                                  iso.consistent(bank.hypotheses, scope, active), k)

    def explained(self, bank: HypothesisBank, snapshot: np.ndarray | None) -> bool:
        """Whether this epoch's own tests (`snapshot`, on `bank`, the one they were
        computed on) accept every minimal explanation of the verdict: one epoch that
        contradicts them (a new fault, a spike, between two looks) gives no rate."""
        if self.verdict is None or snapshot is None or snapshot.size != len(bank.hypotheses):
            return False
        index = bank.index
        for h in self.verdict.minimal:
            i = index.get(h)
            if i is None or snapshot[i] > bank.thresholds[i]:
                return False
        return True

    def quarantined_rate(self, clear: tuple[int, ...], m: np.ndarray, explained: bool,
                         partial: ReportingSets, flt: CompensationFilter | None,
                         errors: CompensationError | None, sigma: float
                         ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """During a detection: the rate through the active sensors no explanation blames
        (`clear`), when they span 3-D, this epoch is `explained` and every explanation's
        test bounds the fault they may still carry (their covariance grows by it:
        `IsolationTest.hidden_variance`); else none."""
        hidden = [self._hidden.get(i, math.inf) for i in clear]
        if len(clear) < 3 or not all(math.isfinite(h) for h in hidden) or not explained:
            return None, None
        rate, cov = partial.rate(clear, m, flt, None if flt is None else errors,
                                 np.array(hidden) * sigma**2)
        if rate is not None:
            self.rate_from = clear
        return rate, cov
