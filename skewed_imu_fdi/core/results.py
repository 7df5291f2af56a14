"""What the engine answers: per epoch a :class:`StepResult` (with its :class:`Event`s),
and on request an :class:`EngineStatus`, the snapshot of its state the diagnostics are made
of. The outputs (outputs/) are pure functions of these records; the state and event
vocabulary is defined here once."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .decision import HypothesisBank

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
    withholding: bool  # a detection withholds the rate (withhold_rate_on_detection)
    sample: int
    last_event: Event | None
    never_reported: tuple[str, ...]
    compensation: bool
    calibrating: bool
    calibrated_at: tuple[int, int] | None  # (stamp ns, sample)
    compensation_uncertainty: float
    mdf_widening: float
    widened: bool
    noise_stddev: float
    measured_noise_stddev: float | None
    noise_mismatch: str  # the noise monitor's text when it finds a mismatch, else ""
    #: the detector's statistic and its threshold: the window's χ² (mvt, glt) or the GLR's
    #: (glr); None before the first test
    detection: tuple[float, float] | None
    rejected: dict[str, int]
    missing: dict[str, int]
    nonphysical: dict[str, int]
    gaps: int
