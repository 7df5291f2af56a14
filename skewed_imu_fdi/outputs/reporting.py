"""What the FDI shows: diagnostic statuses and their schedule, shared by `fdi_node` and
`replay` so that a live run and a replayed bag publish the same thing: pure functions of an
engine's status snapshot (:class:`~..core.results.EngineStatus`) and its configuration.

Vocabulary follows ros/diagnostics `diagnostic_updater`: one status per sensor named
``NODE: SENSOR_ID`` (hardware_id = the sensor id) and a summary ``NODE: array``.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.engine import FdiConfig
from ..core.input_gate import LOSS_WARNING
from ..core.reconfiguration import mode_text
from ..core.results import EXCLUDED, SUSPECT, EngineStatus, Event
from ..core.status import ERROR, OK, STALE, WARN, Status

__all__ = [
    "ERROR", "OK", "STALE", "WARN", "DiagnosticsSchedule", "Status", "diagnostic_statuses",
    "event_text",
]

#: after this many epochs a configured sensor that never reported makes the summary ERROR
NEVER_REPORTED_EPOCHS = 20


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def event_text(ev: Event) -> str:
    who = ", ".join(ev.sensors) if ev.sensors else "sensor not yet known"
    return f"{ev.kind} ({who}) at {ev.stamp_ns * 1e-9:.3f} s, sample {ev.sample}"


def diagnostic_statuses(
    status: EngineStatus,
    config: FdiConfig,
    node_name: str,
    *,
    stale: frozenset[int] = frozenset(),
    input_problem: str = "",
    hardware_prefix: str = "",
) -> list[Status]:
    """Per-sensor statuses and the array summary of an engine's status snapshot; each
    hardware_id starts with `hardware_prefix` (a node's namespace: two robots' gyro_1 are
    two pieces of hardware)."""
    out = [_sensor_status(status, config, node_name, i, i in stale, hardware_prefix)
           for i in range(len(status.sensor_ids))]
    level, msg = _array_level(status, input_problem)
    out.append(Status(level, f"{node_name}: array", msg, hardware_prefix + config.frame_id,
                      tuple(_array_values(status, config))))
    return out


def _sensor_status(status: EngineStatus, config: FdiConfig, node_name: str, i: int,
                   stale: bool, hardware_prefix: str = "") -> Status:
    """One gyro's status: its state, its fault visibility and its own test statistics."""
    sid = status.sensor_ids[i]
    state = status.states[i]
    if stale and state != EXCLUDED:
        level, msg = STALE, "no data"
    elif state == EXCLUDED:
        sample, reason = status.exclusions.get(sid, (-1, "excluded"))
        level, msg = ERROR, f"excluded: {reason} at sample {sample}"
    elif state == SUSPECT:
        level, msg = WARN, "suspect: a detected fault may be on this sensor"
    else:
        level, msg = OK, "healthy"
    values = [("state", "stale" if level == STALE else state),
              ("fault visibility (1 - A_ii)", _fmt(config.geometry.fault_visibility[i]))]
    if status.inputs.missing.get(sid):
        values.append(("epochs without a finite reading", str(status.inputs.missing[sid])))
    stats = status.sensor_statistics[i]
    if not math.isfinite(stats.get("leave_out_threshold", 0.0)):
        # no leave-one-out test in this redundancy mode: no statistic, no threshold
        stats = {k: v for k, v in stats.items() if not k.startswith("leave_out_")}
        values.append(("test without this sensor", f"none in {status.mode}"))
    for key, label in (("leave_out_statistic", "test statistic without this sensor"),
                       ("leave_out_threshold", "threshold without this sensor"),
                       ("dfi", "GLT isolation function DFI")):
        if key in stats:
            values.append((label, _fmt(stats[key])))
    return Status(level, f"{node_name}: {sid}", msg, hardware_prefix + sid, tuple(values))


def _healthy(status: EngineStatus) -> int:
    return sum(1 for s in status.states if s != EXCLUDED)


def _array_level(status: EngineStatus, input_problem: str) -> tuple[int, str]:
    """The array status' level and message: the worst thing there is to say, first."""
    healthy = _healthy(status)
    withheld = status.withholding and status.mode != "no_rate"
    never = status.inputs.never_reported
    epochs = status.sample + 1
    if never and epochs >= NEVER_REPORTED_EPOCHS:
        level, msg = ERROR, (f"{', '.join(never)} never reported in {epochs} "
                             "epochs: check sensor_ids against the names of the messages")
    elif status.mode == "no_rate":
        level, msg = ERROR, f"fewer than 3 healthy sensors ({healthy}): no rate"
    elif input_problem:
        level, msg = ERROR, input_problem
    elif withheld:
        suspects = [s for s, st in zip(status.sensor_ids, status.states, strict=True)
                    if st == SUSPECT]
        level, msg = ERROR, "fault detected, not yet isolated: rate withheld" + (
            f" (suspects {', '.join(suspects)}; the others do not give a rate yet)"
            if suspects and len(suspects) < _healthy(status) else "")
    elif status.detected and status.rate_from:
        suspects = [s for s, st in zip(status.sensor_ids, status.states, strict=True)
                    if st == SUSPECT]
        level, msg = WARN, (f"fault detected, suspects {', '.join(suspects)} quarantined: "
                            f"rate from {', '.join(status.rate_from)}" if suspects else
                            f"excluded {', '.join(status.excluded_ids)}; the rest of the "
                            "episode is watched, its tests' bound in the rate's covariance: "
                            f"rate from {', '.join(status.rate_from)}")
    elif status.inputs.loss_share > LOSS_WARNING:
        level, msg = WARN, (f"input losing messages: {100 * status.inputs.loss_share:.3g} % of the "
                            f"last second's ({status.inputs.lost} lost in all, from the stamps)")
    elif status.compensation.calibrating:
        level, msg = WARN, "calibrating: the compensation filter is estimating the sensor errors"
    elif status.excluded_ids or status.mode in ("detection_only", "no_redundancy"):
        level, msg = WARN, f"degraded: {mode_text(status.mode, status.grouped)}"
    elif status.compensation.widened:
        level, msg = WARN, (
            f"less sensitive: the motion shows sensor errors not estimated well enough "
            f"yet (detectable fault x{status.compensation.mdf_widening:.2g})")
    else:
        level, msg = OK, f"all {healthy} sensors healthy"
    if status.noise.mismatch:
        # whatever else is wrong: at the wrong noise every test is off
        level = max(level, WARN)
        msg = f"{msg}; {status.noise.mismatch}"
    return level, msg


def _array_values(status: EngineStatus, config: FdiConfig) -> list[tuple[str, str]]:
    """The array status' key-values: redundancy, compensation, noise, input problems."""
    last = status.last_event
    values = [
        ("healthy sensors", str(_healthy(status))),
        ("excluded", " ".join(status.excluded_ids) or "none"),
        ("redundancy mode", status.mode),
        ("fault detected", "true" if status.detected else "false"),
        ("suspects", " ".join(s for s, st in zip(status.sensor_ids, status.states,
                                                 strict=True) if st == SUSPECT) or "none"),
        ("rate from", " ".join(status.rate_from) if status.rate_from else
         "none" if status.withholding else "every healthy sensor"),
        ("last event", event_text(last) if last else "none"),
        ("samples", str(status.sample + 1)),
        ("detector", config.detection.detector),
        ("window", str(config.detection.window)),
    ]
    if status.compensation.enabled:
        cal = status.compensation.calibrated_at
        values += [
            ("compensation", "calibrating" if status.compensation.calibrating else "on"),
            ("calibrated at",
             "not yet" if cal is None else f"{cal[0] / 1e9:.3f} s, sample {cal[1]}"),
            ("compensation uncertainty (x noise of the window mean)",
             _fmt(status.compensation.uncertainty)),
            ("detectable fault widened by (compensation error at this motion)",
             _fmt(status.compensation.mdf_widening)),
        ]
    else:
        values.append(("compensation", "off"))
    measured = status.noise.measured
    values += [("noise_stddev (stated)", _fmt(status.noise.stated)),
               ("noise measured from parity", "not yet" if measured is None else _fmt(measured))]
    if status.detection is not None:
        values += [("detection statistic", _fmt(status.detection[0])),
                   ("detection threshold", _fmt(status.detection[1]))]
    for kind, count in sorted(status.inputs.rejected.items()):
        values.append((f"rejected epochs: {kind.replace('_', ' ')}", str(count)))
    for sid, count in sorted(status.inputs.missing.items()):
        values.append((f"epochs without {sid}", str(count)))
    for sid, count in sorted(status.inputs.nonphysical.items()):
        values.append((f"non-physical readings from {sid}", str(count)))
    if status.inputs.gaps:
        values.append(("gaps in the stamps (window restarted)", str(status.inputs.gaps)))
    if status.inputs.lost:
        values.append(("messages lost (from the stamps)", str(status.inputs.lost)))
    if status.inputs.time_restarts:
        values.append(("clock went back (time base restarted)", str(status.inputs.time_restarts)))
    return values


class DiagnosticsSchedule:
    """Publish diagnostics every `period` of stamp time, and at once on an event."""

    def __init__(self, rate_hz: float) -> None:
        self.period_ns = int(round(1e9 / rate_hz)) if rate_hz > 0 else 0
        self._last: int | None = None

    def next_due(self, stamps: np.ndarray, start: int) -> int:
        """The index of the first of `stamps` from `start` on that `due` would find due
        without an event (the last index if none)."""
        if self._last is None:
            return start
        if not self.period_ns:
            return stamps.shape[0] - 1
        late = stamps[start:] - self._last >= self.period_ns
        return start + int(np.argmax(late)) if late.any() else stamps.shape[0] - 1

    def due(self, stamp_ns: int, has_events: bool) -> bool:
        if (
            has_events
            or self._last is None
            or (self.period_ns and stamp_ns - self._last >= self.period_ns)
        ):
            self._last = stamp_ns
            return True
        return False
