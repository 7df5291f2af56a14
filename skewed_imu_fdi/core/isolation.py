"""Isolation that never blames a healthy gyro: set-valued decisions over fault hypotheses.

Every fault set S in scope (the bank's non-empty hypotheses of as many failures as the
redundancy mode isolates: singles, and pairs in `double_isolation`; a failure is a sensor, or
a group of `sensor_groups`) has its own test T_S (`HypothesisBank.statistics`). S is
*consistent* while T_S stays below its quantile; a hypothesis in scope without a parity
relation left can never be rejected, so it always is (two IMUs: either may have failed). A
superset of a consistent set is consistent too, so the decision works with the *minimal*
consistent hypotheses, none of whose proper subsets is consistent:

- exclusion takes their **intersection**: if the true fault set F is consistent, some
  minimal hypothesis lies inside F, so the intersection does too, and an exclusion blames a
  healthy gyro only when F's own test rejected;
- their **union** is the set of suspects: the gyros outside it are healthy under every
  explanation, and the rate comes from them while they span 3-D.

The tests run on the mean of the compensated readings since the detection (so a wrong
explanation, whose non-centrality grows with every sample, is eventually rejected, where a
sliding window would hold it for ever), at looks spaced geometrically in the number of
samples. The probability of wrongly rejecting F is spent over the looks: look j (1, 2, …)
tests at α_j = isolation_error · j₀ / ((j + j₀)(j + j₀ − 1)), which telescopes to
isolation_error (j₀ = LOOK_OFFSET: the first looks, on a few samples, get little of it, for a
false rejection there is the one that can still mislead the verdict), so by the union
bound P(F ever rejected in an episode) ≤ isolation_error, whatever the fault's size, shape
(bias, ramp: its mean stays in the span of F's columns) or start. A rejection is kept for the
episode: the explanations only shrink as data comes in.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special

Hypothesis = tuple[int, ...]

#: the number of samples between two looks grows by this factor (at most 10 % later than
#: testing at every sample, over a log number of looks)
LOOK_GROWTH = 1.1


#: j₀ of the α spending: the first j₀ looks spend half of isolation_error between them
LOOK_OFFSET = 20


def look_alpha(look: int, isolation_error: float) -> float:
    """α of look j (1, 2, …): isolation_error · j₀ / ((j + j₀)(j + j₀ − 1)); the looks'
    sum is isolation_error."""
    a = look + LOOK_OFFSET
    return isolation_error * LOOK_OFFSET / (a * (a - 1))


def next_look(samples: int) -> int:
    """The sample count of the look after the one at `samples` (≥ samples + 1)."""
    return max(samples + 1, math.ceil(samples * LOOK_GROWTH))


def capacity(mode: str) -> int:
    """How many failures the isolation weighs in a redundancy mode: two in
    double_isolation, else one (a pair on five gyros leaves no parity relation, so it would
    explain every alarm and nothing would ever be isolated)."""
    return 2 if mode == "double_isolation" else 1


def in_scope(hypotheses: Sequence[Hypothesis], events: np.ndarray, failures: int
             ) -> np.ndarray:
    """Which hypotheses the isolation weighs: the non-empty ones of at most `failures`
    failures (`events`: the groups each touches)."""
    return np.array([bool(h) and e <= failures for h, e in zip(hypotheses, events,
                                                                strict=True)], dtype=bool)


def minimal_consistent(hypotheses: Sequence[Hypothesis], consistent: np.ndarray
                       ) -> tuple[Hypothesis, ...]:
    """The consistent hypotheses none of whose proper subsets is consistent."""
    cons = [set(h) for h, ok in zip(hypotheses, consistent, strict=True) if ok]
    out = []
    for h, ok in zip(hypotheses, consistent, strict=True):
        if ok and not any(c < set(h) for c in cons):
            out.append(tuple(h))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class Verdict:
    """What the consistent hypotheses say: the minimal ones, what every one of them blames
    (to exclude), and what any of them blames (the suspects)."""

    minimal: tuple[Hypothesis, ...]
    exclude: Hypothesis
    suspects: frozenset[int]

    @property
    def explained(self) -> bool:
        """Some hypothesis in scope explains the data (else: a fault beyond the scope)."""
        return bool(self.minimal)


def verdict(minimal: tuple[Hypothesis, ...], active: Sequence[int]) -> Verdict:
    """Exclude the intersection of the minimal hypotheses, suspect their union; with none,
    every active sensor is a suspect and nothing is excluded."""
    if not minimal:
        return Verdict((), (), frozenset(active))
    inter = set(minimal[0]).intersection(*minimal[1:])
    union = frozenset().union(*minimal)
    return Verdict(minimal, tuple(sorted(inter)), union)


class _MeanSinceDetection:
    """The running sums since a detection of one vector per epoch (and of the rates), and
    the schedule of the looks at their mean (`next_look`)."""

    def _clear(self) -> None:
        self._sum: np.ndarray | None = None
        self._rate_sum = np.zeros(3)
        self._rates = 0
        self.samples = 0
        self.looks = 0
        self._next = 1

    def push(self, x: np.ndarray, w: np.ndarray | None) -> bool:
        """Add one epoch's vector x and its rate w (None: none); whether this is a look."""
        if self._sum is None:
            self._sum = np.array(x, dtype=float)
        else:
            self._sum += x
        if w is not None:
            self._rate_sum += w
            self._rates += 1
        self.samples += 1
        return self.samples >= self._next

    def mean(self) -> np.ndarray:
        assert self._sum is not None
        return self._sum / self.samples

    def mean_rate(self) -> np.ndarray | None:
        return self._rate_sum / self._rates if self._rates else None

    def _count_look(self) -> None:
        self.looks += 1
        self._next = next_look(self.samples)


class IsolationTest(_MeanSinceDetection):
    """The episode's sequential isolation test: the sum of the compensated readings (and of
    the rates) since the detection, tested at the looks, with the rejections it has made.

    Rejections are kept by the set of sensors a test keeps (its parity space): after an
    exclusion the reduced bank's hypothesis S keeps what S ∪ excluded kept, the same test.
    The episode explains at most `failures` failures (the scope at its detection); an
    exclusion spends what it removed, so the rest is weighed with what is left: after one
    gyro of a pair goes, the reduced array's pairs would be three failures in the episode.
    After an exclusion "nothing more" is an explanation too (the empty hypothesis: the
    reduced array's detection test on the mean since the detection), and the first one
    the evidence allows when the excluded sensors were the whole fault.
    """

    def __init__(self, isolation_error: float) -> None:
        self.isolation_error = isolation_error
        self._clear()
        self._rejected: set[tuple[int, ...]] = set()
        self.failures = 0
        self.spent = False

    def reset(self, failures: int) -> None:
        """A new episode of at most `failures` failures: no data, no look, no rejection."""
        self.failures = failures
        self.spent = False
        self._clear()
        self._rejected.clear()

    def spend(self, failures: int) -> None:
        """An exclusion of `failures` failures within the episode."""
        self.failures = max(0, self.failures - failures)
        self.spent = True

    def scope(self, events: np.ndarray, scope: np.ndarray) -> np.ndarray:
        """The bank's `scope` narrowed to the failures the episode has left, with the empty
        hypothesis (events 0) once an exclusion has been made."""
        out = scope & (events <= self.failures)
        if self.spent:
            out = out | (events == 0)
        return out

    def detects(self, active: Sequence[int]) -> bool:
        """After an exclusion: whether the test rejected "nothing more" on the reduced array
        (the rest of the fault set is there, whatever the detection test of one epoch
        says)."""
        return self.spent and tuple(sorted(active)) in self._rejected

    def threshold(self, dof: int, look: int) -> float:
        return look_threshold(dof, look, self.isolation_error)

    def look(self, hypotheses: Sequence[Hypothesis], dof: np.ndarray, T: np.ndarray,
             active: Sequence[int], scale: float = 1.0) -> None:
        """Test every hypothesis in scope on its statistic T (of the mean since the
        detection) at this look's level (χ² quantiles times `scale`, threshold_scale), and
        keep the rejections."""
        self._count_look()
        act = frozenset(active)
        for h, d, t in zip(hypotheses, dof, T, strict=True):
            if d > 0 and t > scale * self.threshold(int(d), self.looks):
                self._rejected.add(tuple(sorted(act.difference(h))))

    def hidden_variance(self, v: Verdict, hypotheses: Sequence[Hypothesis], dof: np.ndarray,
                        shares: np.ndarray, active: Sequence[int], unc: float | np.ndarray,
                        scale: float = 1.0) -> dict[int, float]:
        """Per sensor outside the suspects, the variance (σ² units) to give a bias it may
        still carry: the true fault set may be larger than a minimal explanation M, and the
        rest of it is then only bounded by M's test, thr_M (1/k + λ) / share_M(j) with
        share_M(j) the squared norm of sensor j's column in M's parity rows (`shares`,
        hypotheses × active), the largest over the minimal explanations; inf where one of
        them cannot see j. It shrinks as 1/k, as the explanations sharpen."""
        lam = float(np.max(unc)) if isinstance(unc, np.ndarray) else float(unc)
        index = {h: i for i, h in enumerate(hypotheses)}
        out: dict[int, float] = {}
        for a, j in enumerate(active):
            if j in v.suspects:
                continue
            worst = 0.0
            for M in v.minimal:
                i = index[M]
                share = shares[i, a]
                if dof[i] == 0 or share < 1e-9:
                    worst = math.inf
                    break
                thr = scale * self.threshold(int(dof[i]), max(self.looks, 1))
                worst = max(worst, thr * (1.0 / self.samples + lam) / share)
            out[j] = worst
        return out

    def thresholds(self, dof: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """The last look's threshold per hypothesis (inf without a parity relation)."""
        look = max(self.looks, 1)
        return np.array([scale * self.threshold(int(d), look) if d > 0 else math.inf
                         for d in dof])

    def consistent(self, hypotheses: Sequence[Hypothesis], scope: np.ndarray,
                   active: Sequence[int]) -> np.ndarray:
        """Per hypothesis: in `scope` and never rejected in this episode."""
        act = frozenset(active)
        return np.array([s and tuple(sorted(act.difference(h))) not in self._rejected
                         for h, s in zip(hypotheses, scope, strict=True)], dtype=bool)

    def verdict(self, hypotheses: Sequence[Hypothesis], scope: np.ndarray,
                active: Sequence[int]) -> Verdict:
        """The verdict of the rejections so far (before the first look: every hypothesis in
        scope is consistent, so the singles are the minimal ones)."""
        return verdict(minimal_consistent(hypotheses, self.consistent(hypotheses, scope,
                                                                      active)), active)


class FaultEvidence(_MeanSinceDetection):
    """Whether the epochs since a detection that passed the glitch gate hold a fault: the
    detection test ("no fault") on their mean, at the isolation test's looks and levels.
    Once it rejects, the episode goes on whatever the window says (a fault below the
    window's limit shows on a longer mean and stays suspected until it is isolated); a
    glitch the gate left out never reaches it. Before an exclusion only: after one,
    `IsolationTest.detects` weighs "nothing more"."""

    def __init__(self, isolation_error: float) -> None:
        self.isolation_error = isolation_error
        #: the hypothesis bank whose parity values it sums (set by the caller)
        self.bank: object | None = None
        self.reset()

    def reset(self) -> None:
        """No epoch, no look (a new episode, or another bank's parity values)."""
        self._clear()
        self.shown = False

    def look(self, statistic: float, dof: int, scale: float = 1.0) -> None:
        """Test "no fault" (`statistic`, χ² of `dof` under it) at this look's level."""
        self._count_look()
        if dof > 0 and statistic > scale * look_threshold(dof, self.looks,
                                                          self.isolation_error):
            self.shown = True


@functools.lru_cache(maxsize=4096)
def look_threshold(dof: int, look: int, isolation_error: float) -> float:
    """The χ² quantile of look j's level (`look_alpha`)."""
    return float(special.chdtri(dof, look_alpha(look, isolation_error)))
