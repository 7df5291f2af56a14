"""The fault state a program reads (``fdi/fault_state``): the health of each sensor and
group, the redundancy mode and the last event, as a ``diagnostic_msgs/DiagnosticArray`` whose
fields hold values, not prose (README, 'The fault state').

Statuses, in this order:

* one per sensor: name = the sensor id, hardware_id = its group, level OK (healthy), WARN
  (suspect), ERROR (excluded) or STALE (no data); values ``state`` (healthy, suspect,
  excluded, stale), ``group``, ``excluded_by`` (why it was excluded: ``isolated``,
  ``by_hand``, ``missing``, ``never_reported``, ``dropping_out``; empty while active);
* with sensor_groups, one per group: name ``group:NAME``, hardware_id NAME, the worst level
  of its sensors; values ``healthy`` (count), ``sensors`` (its ids, space separated),
  ``state`` (healthy, degraded: some sensors out, excluded: all out);
* last, ``array``: level OK, WARN (a sensor out, a fault detected, or the mode
  detection_only or no_redundancy), ERROR (no rate: fewer than 3 sensors active and with
  data; the rate withheld: a fault detected and not yet isolated; or the input refused),
  STALE (no sensor has data); values ``redundancy_mode``, ``healthy`` (active sensors with
  data),
  ``excluded`` (ids, space separated), ``fault_detected`` (true, false), ``calibrating``,
  ``last_event_kind`` (detected, isolated, ambiguous or empty), ``last_event_sensors``,
  ``last_event_stamp_ns``, ``last_event_sample``, ``input_problem`` (why the last input
  was refused, empty when it was taken).
"""

from __future__ import annotations

from ..core.engine import FdiConfig
from ..core.results import EXCLUDED, SUSPECT, EngineStatus
from ..core.status import ERROR, OK, STALE, WARN, Status
from ..topics import FAULT_STATE_TOPIC

__all__ = ["FAULT_STATE_TOPIC", "fault_state_statuses"]



def _why(reason: str) -> str:
    """A one-word cause from an exclusion's reason (`FdiEngine.exclude_sensors`' texts)."""
    if reason.startswith("isolated"):
        return "isolated"
    if reason.startswith("excluded by hand"):
        return "by_hand"
    if reason.startswith("never reported"):
        return "never_reported"
    if reason.startswith("no finite"):
        return "missing"
    if reason.startswith("silent in"):
        return "dropping_out"
    return "excluded"


def fault_state_statuses(status: EngineStatus, config: FdiConfig,
                         stale: frozenset[int] = frozenset(),
                         hardware_prefix: str = "", input_problem: str = "") -> list[Status]:
    """The statuses of ``fdi/fault_state`` for an engine's status snapshot (`stale`: the
    sensors without data; `input_problem`: why the last input was refused, if it was)."""
    ids = status.sensor_ids
    groups = config.inputs.sensor_groups or ids
    out: list[Status] = []
    levels: list[int] = []
    for i, sid in enumerate(ids):
        state = status.states[i]
        if state == EXCLUDED:
            level, word = ERROR, "excluded"
            why = _why(status.exclusions.get(sid, (-1, ""))[1])
        elif i in stale:
            level, word, why = STALE, "stale", ""
        elif state == SUSPECT:
            level, word, why = WARN, "suspect", ""
        else:
            level, word, why = OK, "healthy", ""
        levels.append(level)
        out.append(Status(level, sid, word, hardware_prefix + groups[i],
                          (("state", word), ("group", groups[i]), ("excluded_by", why))))
    if config.inputs.sensor_groups:
        for g in dict.fromkeys(groups):
            members = [i for i, gi in enumerate(groups) if gi == g]
            healthy = sum(status.states[i] != EXCLUDED for i in members)
            word = "healthy" if healthy == len(members) else "excluded" if not healthy \
                else "degraded"
            out.append(Status(max(levels[i] for i in members), f"group:{g}", word,
                              hardware_prefix + g,
                              (("state", word), ("healthy", str(healthy)),
                               ("sensors", " ".join(ids[i] for i in members)))))
    excluded = set(status.excluded_ids)
    healthy = sum(1 for i, sid in enumerate(ids) if sid not in excluded and i not in stale)
    if healthy == 0 and len(excluded) < len(ids):
        level = STALE  # nothing comes in
    elif status.mode == "no_rate" or healthy < 3 or input_problem or \
            (status.detected and status.withholding):
        level = ERROR
    elif status.excluded_ids or status.detected or \
            status.mode in ("detection_only", "no_redundancy"):
        level = WARN
    else:
        level = OK
    ev = status.last_event
    # a stale array says why (no sensor reports, or the node takes no input), not its mode
    message = f"stale: {input_problem or 'no sensor reports'}" if level == STALE \
        else status.mode
    out.append(Status(level, "array", message, hardware_prefix + config.frame_id, (
        ("redundancy_mode", status.mode),
        ("healthy", str(healthy)),
        ("excluded", " ".join(status.excluded_ids)),
        ("fault_detected", "true" if status.detected else "false"),
        ("suspects", " ".join(s for s, st in zip(ids, status.states, strict=True)
                              if st == SUSPECT)),
        ("rate_withheld", "true" if status.detected and status.withholding else "false"),
        ("rate_from", " ".join(status.rate_from)),
        ("calibrating", "true" if status.compensation.calibrating else "false"),
        ("last_event_kind", ev.kind if ev else ""),
        ("last_event_sensors", " ".join(ev.sensors) if ev else ""),
        ("last_event_stamp_ns", str(ev.stamp_ns) if ev else ""),
        ("last_event_sample", str(ev.sample) if ev else ""),
        ("input_problem", input_problem),
    )))
    return out
