"""What the FDI shows: diagnostic statuses and their schedule, shared by `fdi_node` and
`replay` so that a live run and a replayed bag publish the same thing (pure Python).

Vocabulary follows ros/diagnostics `diagnostic_updater`: one status per sensor named
``NODE: SENSOR_ID`` (hardware_id = the sensor id) and a summary ``NODE: array``.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.engine import EXCLUDED, SUSPECT, Event, FdiEngine
from ..core.reconfiguration import MODES

OK, WARN, ERROR, STALE = 0, 1, 2, 3
#: after this many epochs a configured sensor that never reported makes the summary ERROR
NEVER_REPORTED_EPOCHS = 20


@dataclass(frozen=True)
class Status:
    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def event_text(ev: Event) -> str:
    who = ", ".join(ev.sensors) if ev.sensors else "sensor not yet known"
    return f"{ev.kind} ({who}) at {ev.stamp_ns * 1e-9:.3f} s, sample {ev.sample}"


def diagnostic_statuses(
    engine: FdiEngine,
    node_name: str,
    *,
    stale: frozenset[int] = frozenset(),
    input_problem: str = "",
) -> list[Status]:
    """Per-sensor statuses and the array summary for the engine's current state."""
    stats = engine.sensor_statistics()
    excl_reason = {s: (sample, reason) for sample, sensors, reason in engine.exclusion_log
                   for s in sensors}
    out = [_sensor_status(engine, node_name, i, i in stale, stats[i], excl_reason)
           for i in range(engine.n)]
    level, msg = _array_level(engine, input_problem)
    out.append(Status(level, f"{node_name}: array", msg, engine.config.frame_id,
                      tuple(_array_values(engine))))
    return out


def _sensor_status(engine: FdiEngine, node_name: str, i: int, stale: bool,
                   stats: dict[str, float],
                   excl_reason: dict[str, tuple[int, str]]) -> Status:
    """One gyro's status: its state, its fault visibility and its own test statistics."""
    sid = engine.sensor_ids[i]
    state = engine.states[i]
    if stale and state != EXCLUDED:
        level, msg = STALE, "no data"
    elif state == EXCLUDED:
        sample, reason = excl_reason.get(sid, (-1, "excluded"))
        level, msg = ERROR, f"excluded: {reason} at sample {sample}"
    elif state == SUSPECT:
        level, msg = WARN, "suspect: a detected fault may be on this sensor"
    else:
        level, msg = OK, "healthy"
    values = [("state", "stale" if level == STALE else state),
              ("fault visibility (1 - A_ii)", _fmt(engine.geometry.fault_visibility[i]))]
    if engine.missing.get(sid):
        values.append(("epochs without a finite reading", str(engine.missing[sid])))
    for key, label in (("leave_out_statistic", "test statistic without this sensor"),
                       ("leave_out_threshold", "threshold without this sensor"),
                       ("dfi", "GLT isolation function DFI")):
        if key in stats:
            values.append((label, _fmt(stats[key])))
    return Status(level, f"{node_name}: {sid}", msg, sid, tuple(values))


def _healthy(engine: FdiEngine) -> int:
    return sum(1 for s in engine.states if s != EXCLUDED)


def _array_level(engine: FdiEngine, input_problem: str) -> tuple[int, str]:
    """The array status' level and message: the worst thing there is to say, first."""
    cfg = engine.config
    healthy = _healthy(engine)
    withheld = engine.detected and cfg.withhold_rate_on_detection and engine.mode != "no_rate"
    never = engine.never_reported
    if never and engine.sample + 1 >= NEVER_REPORTED_EPOCHS:
        level, msg = ERROR, (f"{', '.join(never)} never reported in {engine.sample + 1} "
                             "epochs: check sensor_ids against the names of the messages")
    elif engine.mode == "no_rate":
        level, msg = ERROR, f"fewer than 3 healthy sensors ({healthy}): no rate"
    elif input_problem:
        level, msg = ERROR, input_problem
    elif withheld:
        level, msg = ERROR, "fault detected, not yet isolated: rate withheld"
    elif engine.calibrating:
        level, msg = WARN, "calibrating: the compensation filter is estimating the sensor errors"
    elif engine.excluded or engine.mode in ("detection_only", "no_redundancy"):
        level, msg = WARN, f"degraded: {MODES[engine.mode]}"
    elif engine.widened:
        level, msg = WARN, (
            f"less sensitive: the motion shows sensor errors not estimated well enough "
            f"yet (detectable fault x{engine.mdf_widening:.2g})")
    else:
        level, msg = OK, f"all {healthy} sensors healthy"
    if engine.noise.mismatch:
        # whatever else is wrong: at the wrong noise every test is off
        level = max(level, WARN)
        msg = f"{msg}; {engine.noise.text()}"
    return level, msg


def _array_values(engine: FdiEngine) -> list[tuple[str, str]]:
    """The array status' key-values: redundancy, compensation, noise, input problems."""
    cfg = engine.config
    last = engine.events[-1] if engine.events else None
    values = [
        ("healthy sensors", str(_healthy(engine))),
        ("excluded", ", ".join(engine.excluded_ids) or "none"),
        ("redundancy mode", engine.mode),
        ("fault detected", "yes" if engine.detected else "no"),
        ("last event", event_text(last) if last else "none"),
        ("samples", str(engine.sample + 1)),
        ("detector", cfg.detector),
        ("window", str(cfg.window)),
    ]
    if engine.filter is not None:
        cal = engine.calibrated_at
        values += [
            ("compensation", "calibrating" if engine.calibrating else "on"),
            ("calibrated at",
             "not yet" if cal is None else f"{cal[0] / 1e9:.3f} s, sample {cal[1]}"),
            ("compensation uncertainty (x noise of the window mean)",
             _fmt(engine.compensation_uncertainty)),
            ("detectable fault widened by (compensation error at this motion)",
             _fmt(engine.mdf_widening)),
        ]
    else:
        values.append(("compensation", "off"))
    measured = engine.noise.measured
    values += [("noise_stddev (stated)", _fmt(engine.sigma)),
               ("noise measured from parity", "not yet" if measured is None else _fmt(measured))]
    T = engine.last_statistics
    if T.size:
        values += [("detection statistic", _fmt(T[0])),
                   ("detection threshold", _fmt(engine.bank.thresholds[0]))]
    for kind, count in sorted(engine.rejected.items()):
        values.append((f"rejected epochs: {kind.replace('_', ' ')}", str(count)))
    for sid, count in sorted(engine.missing.items()):
        values.append((f"epochs without {sid}", str(count)))
    for sid, count in sorted(engine.nonphysical.items()):
        values.append((f"non-physical readings from {sid}", str(count)))
    if engine.gaps:
        values.append(("gaps in the stamps (window restarted)", str(engine.gaps)))
    return values


class DiagnosticsSchedule:
    """Publish diagnostics every `period` of stamp time, and at once on an event."""

    def __init__(self, rate_hz: float) -> None:
        self.period_ns = int(round(1e9 / rate_hz)) if rate_hz > 0 else 0
        self._last: int | None = None

    def due(self, stamp_ns: int, has_events: bool) -> bool:
        if (
            has_events
            or self._last is None
            or (self.period_ns and stamp_ns - self._last >= self.period_ns)
        ):
            self._last = stamp_ns
            return True
        return False
