"""An epoch with some active sensors silent (missing, NaN or infinite) or reading more
than `max_rate` (non-physical: a corrupted value, never a rate): the tests and the
compensation filter skip it (their windows and estimates need every active sensor); the
rate comes from the sensors that did report, if three or more span the space and their own
snapshot test (`partial.ReportingSets.disagree`) accepts them; a sensor silent for longer
than `missing_timeout` (stamp time), or too often, is excluded as faulty: that needs no
parity, so it works down to the last three."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .management import Epoch
from .results import ISOLATED, StepResult

if TYPE_CHECKING:
    from .engine import FdiEngine


def partial_epoch(engine: FdiEngine, stamp_ns: int, m: np.ndarray) -> StepResult:
    """The result of an epoch some active sensors did not report in (`m` NaN or beyond
    max_rate there), with the exclusions of sensors silent too long."""
    gate, red, comp = engine.gate, engine.redundancy, engine.compensation
    silent = gate.silent(m, red.active)
    if len(silent) == len(red.active):
        return engine.reject(stamp_ns, "no usable reading from any sensor", "no_reading")
    engine.sample += 1
    at = Epoch(stamp_ns, engine.sample, [])
    gate.accept_partial(stamp_ns, silent, red.active)
    stale, secs, never = gate.stale(stamp_ns)
    if stale:
        _exclude_silent(engine, at, stale,
                 "never reported (check sensor_ids against the names of the messages)"
                 if never else f"no finite, physical reading for {secs:.3g} s")
    dropping, k = gate.dropping_out(silent, engine.sample, stamp_ns, red.active)
    if dropping:
        _exclude_silent(engine, at, dropping,
                 f"silent in {k} of the last {gate.dropout_span} epochs")
    rate = cov = None
    reporting = tuple(i for i in red.active if abs(m[i]) <= gate.max_rate)
    disagree = ""
    if 4 <= len(reporting) < len(red.active):
        disagree = _test_reporting(engine, reporting, m)
    if engine.detected and engine.config.isolation.withhold_rate_on_detection:
        # a detection on: only the sensors no explanation blames (consistent_sets)
        reporting = tuple(i for i in reporting if i not in engine.episode.suspects) \
            if engine.flags.sets else ()
    if len(reporting) >= 3 and not disagree:
        rate, cov = engine.partial.rate(reporting, m, comp.filter, comp.errors)
    who = ", ".join(engine.sensor_ids[i] for i in silent) or "-"
    return StepResult(
        stamp_ns, engine.sample, True, f"no finite, physical reading from {who}{disagree}",
        red.states, tuple(at.events), rate, cov, engine.detected, red.mode, engine.calibrating,
    )


def _exclude_silent(engine: FdiEngine, at: Epoch, sensors: tuple[int, ...],
                    reason: str) -> None:
    engine.management.emit(at, ISOLATED, sensors)
    engine.management.exclude(at.sample, sensors, reason)
    engine.redundancy.refresh_states(engine.episode.suspects)
    engine.compensation.lin = None


def _test_reporting(engine: FdiEngine, reporting: tuple[int, ...], m: np.ndarray) -> str:
    """The snapshot detection test on the gyros that did report (`ReportingSets.
    disagree`). With compensation its widening is the full active set's at this epoch's
    rate: the reporting set's parity space lies inside the active set's, so that bounds
    it."""
    red, comp = engine.redundancy, engine.compensation
    flt = comp.filter if len(red.active) >= 3 else None
    rows = list(reporting)
    r = m[rows]
    if flt is None:
        return engine.partial.disagree(reporting, r, 0.0)
    A = flt.effective_axes()[rows]
    r = r - flt.biases()[rows]
    return engine.partial.disagree(reporting, r, comp.reporting_uncertainty(A, r, red.active),
                                   A)
