"""The package's one diagnostic status record and its levels (diagnostic_msgs'
DiagnosticStatus as plain values): what the diagnostics, fdi/statistics, fdi/fault_state,
sim/faults and the latency status are made of, before any message is built."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

__all__ = ["ERROR", "OK", "STALE", "WARN", "Status"]

#: the levels of diagnostic_msgs/DiagnosticStatus
OK, WARN, ERROR, STALE = 0, 1, 2, 3


class Status(NamedTuple):
    """One diagnostic_msgs/DiagnosticStatus."""

    level: int  # OK, WARN, ERROR or STALE
    name: str
    message: str
    hardware_id: str
    values: Sequence[tuple[str, str]]  # (key, value)
