"""What the engine answers: per epoch a :class:`StepResult` (with its :class:`Event`s),
and on request an :class:`EngineStatus`, the snapshot of its state the diagnostics are made
of. The outputs (outputs/) are pure functions of these records; the state and event
vocabulary is defined here once."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .decision import NO_DECISION, Decision, HypothesisBank

#: the states of a sensor
HEALTHY, SUSPECT, EXCLUDED = "healthy", "suspect", "excluded"
#: the kinds of event
DETECTED, ISOLATED, AMBIGUOUS = "detected", "isolated", "ambiguous"


@dataclass(frozen=True)
class Event:
    """A detection, isolation or ambiguity, with the sensors it names (ids)."""

    stamp_ns: int
    sample: int
    kind: str
    sensors: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "stamp": self.stamp_ns / 1e9,
            "sample": self.sample,
            "kind": self.kind,
            "sensors": list(self.sensors),
        }


@dataclass(frozen=True, slots=True)
class StepResult:
    """The engine's answer for one epoch."""

    stamp_ns: int
    sample: int
    accepted: bool
    reason: str
    states: tuple[str, ...]
    events: tuple[Event, ...]
    rate: np.ndarray | None
    rate_covariance: np.ndarray | None
    detected: bool
    mode: str
    calibrating: bool
    #: the test statistics of an accepted epoch, for the outputs: the window's and this
    #: epoch's own per hypothesis, GLT's isolation functions, and the hypothesis bank they
    #: were computed on (None for a rejected epoch)
    statistics: np.ndarray | None = None
    snapshot_statistics: np.ndarray | None = None
    dfi: np.ndarray | None = None
    bank: HypothesisBank | None = None
    #: the stream's time for a rejected epoch (whose own stamp may be anything): the last
    #: accepted stamp, 0 before the first
    stream_stamp_ns: int = 0
    #: detector glr: (its statistic G, its threshold h, the change lag k its maximum found;
    #: `statistics` are then every hypothesis' on the mean of those k epochs)
    glr: tuple[float, float, int] | None = None
    #: during a detection (isolation_rule consistent_sets): the isolation test's last look
    isolation: IsolationLook | None = None
    #: the decision on this epoch's tests (NO_DECISION: none, or no test this epoch)
    decision: Decision = NO_DECISION
    #: sqrt(1 + k·λ): how much the compensation error widens the window test's MDF (the
    #: last test's, for an epoch without one)
    widening: float = 1.0


@dataclass(frozen=True, slots=True)
class IsolationLook:
    """The isolation test's last look (`core/isolation.py`): per hypothesis of the bank its
    statistic on the mean since the detection, that look's threshold (inf: no test), and
    whether it is still consistent (never rejected in the episode, and in scope); the
    samples the mean held."""

    statistics: np.ndarray
    thresholds: np.ndarray
    consistent: np.ndarray
    samples: int


@dataclass(frozen=True, slots=True)
class InputCounts:
    """What the input gate kept out or missed (`FdiEngine.status`)."""

    never_reported: tuple[str, ...]
    #: the refused epochs by kind
    rejected: dict[str, int]
    #: per sensor id, the epochs without a finite, physical reading; those of them finite
    #: but above max_rate
    missing: dict[str, int]
    nonphysical: dict[str, int]
    #: the accepted epochs after a gap longer than max_gap (the windows restarted)
    gaps: int
    #: how often the time base restarted (the clock went back, confirmed)
    time_restarts: int = 0
    #: messages lost, counted from the stamps (`InputGate.lost`), and their share over the
    #: last second
    lost: int = 0
    loss_share: float = 0.0


@dataclass(frozen=True, slots=True)
class CompensationState:
    """The compensation filter's state (`FdiEngine.status`)."""

    enabled: bool
    calibrating: bool
    calibrated_at: tuple[int, int] | None  # (stamp ns, sample)
    #: compensation_uncertainty (k·λ at the last filter epoch)
    uncertainty: float
    #: how much the compensation error widens the detectable fault now, and whether that
    #: is more than WIDENED_MDF (the FDI is less sensitive)
    mdf_widening: float
    widened: bool


@dataclass(frozen=True, slots=True)
class NoiseState:
    """The noise stated and measured from the parity residual (`noise.NoiseMonitor`)."""

    stated: float
    measured: float | None
    #: the monitor's text when it finds a mismatch, else ""
    mismatch: str


@dataclass(frozen=True, slots=True)
class EngineStatus:
    """The engine's state at one moment, for the diagnostics (`FdiEngine.status`)."""

    sensor_ids: tuple[str, ...]
    states: tuple[str, ...]
    #: per sensor: its leave-one-out statistic and threshold, GLT's DFI (what there is)
    sensor_statistics: tuple[dict[str, float], ...]
    #: per excluded sensor id: the sample and the reason of its exclusion
    exclusions: dict[str, tuple[int, str]]
    excluded_ids: tuple[str, ...]
    mode: str
    detected: bool
    #: a detection withholds the rate (withhold_rate_on_detection): none goes out (with
    #: consistent_sets, the sensors no explanation blames do not span 3-D, or their faults
    #: are not bounded yet)
    withholding: bool
    sample: int
    last_event: Event | None
    compensation: CompensationState
    noise: NoiseState
    #: the detector's statistic and its threshold: the window's χ² (mvt, glt) or the GLR's
    #: (glr); None before the first test
    detection: tuple[float, float] | None
    inputs: InputCounts
    #: the array has sensor_groups (the modes are stated for groups)
    grouped: bool = False
    #: during a detection (consistent_sets), the sensors the rate comes from: those no
    #: minimal explanation blames; () when no rate goes out or no detection is on
    rate_from: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class QuietRun:
    """Consecutive accepted epochs that `FdiEngine.step_block` processed at once: nothing
    alarmed, so the states, the mode and the bank stay as they were (per epoch: the stamps,
    the rates and their covariances, the window's and each epoch's own statistics)."""

    first_sample: int
    stamps: np.ndarray  # (B,) int64
    rates: np.ndarray | None  # (B, 3), None while the rate is not available
    rate_covariances: np.ndarray | None  # (B, 3, 3), or (3, 3) the same for every epoch
    #: (B, hypotheses), or None when the caller did not ask for them (the StepResults then
    #: carry none)
    statistics: np.ndarray | None
    snapshot_statistics: np.ndarray | None
    states: tuple[str, ...]
    mode: str
    bank: HypothesisBank
    #: GLT's isolation functions: per epoch (B × sensors), or one row (empty, MVT) that
    #: every epoch carries, or None (GLT without statistics)
    dfi: np.ndarray | None
    #: detector glr: per epoch its statistic G (B), its threshold, its change lag k (B)
    glr: tuple[np.ndarray, float, np.ndarray] | None = None
    #: the window's and the last epoch's own statistics after the run's last epoch (also
    #: when `statistics` is None), and the window test's widening then
    final: tuple[np.ndarray, np.ndarray, float] | None = None

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def results(self) -> Iterator[StepResult]:
        """The StepResult of each epoch, as `FdiEngine.step_array` gives it."""
        for e in range(len(self)):
            yield self.result(e)

    def last_result(self) -> StepResult:
        """The StepResult of the run's last epoch, with its statistics."""
        last = self.result(len(self) - 1)
        if self.final is None:
            return last
        T, T1, widening = self.final
        return dataclasses.replace(last, statistics=T, snapshot_statistics=T1,
                                   widening=widening)

    def result(self, e: int) -> StepResult:
        """The StepResult of epoch e of the run (0 ≤ e < len)."""
        cov, rates, stats, snap, dfi = (self.rate_covariances, self.rates, self.statistics,
                                        self.snapshot_statistics, self.dfi)
        glr = None if self.glr is None else \
            (float(self.glr[0][e]), self.glr[1], int(self.glr[2][e]))
        return StepResult(
            int(self.stamps[e]), self.first_sample + e, True, "", self.states, (),
            None if rates is None else rates[e],
            None if cov is None else (cov if cov.ndim == 2 else cov[e]),
            False, self.mode, False, None if stats is None else stats[e],
            None if snap is None else snap[e],
            dfi[e] if dfi is not None and dfi.ndim == 2 else dfi, self.bank, glr=glr)


@dataclass
class BlockResult:
    """What `FdiEngine.step_block` answers for a block of epochs: runs of quiet epochs
    (:class:`QuietRun`) and the StepResult of every other epoch, in order."""

    pieces: list[QuietRun | StepResult]

    def __len__(self) -> int:
        return sum(len(p) if isinstance(p, QuietRun) else 1 for p in self.pieces)

    def results(self) -> Iterator[StepResult]:
        """Every epoch's StepResult, in order."""
        for p in self.pieces:
            if isinstance(p, QuietRun):
                yield from p.results()
            else:
                yield p

    @property
    def events(self) -> list[Event]:
        return [e for p in self.pieces if not isinstance(p, QuietRun) for e in p.events]

    def rates(self) -> Iterator[tuple[int, np.ndarray]]:
        """(stamp ns, rate) of every epoch with a rate."""
        for p in self.pieces:
            if isinstance(p, QuietRun):
                if p.rates is not None:
                    yield from zip(p.stamps.tolist(), p.rates, strict=True)
            elif p.rate is not None:
                yield p.stamp_ns, p.rate
