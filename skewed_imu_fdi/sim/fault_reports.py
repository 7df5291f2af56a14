"""What the simulator reports about its injected faults on sim/faults, shared by `simulate`
(into a bag) and `simulator_node` (live): one status per fault, and when to send them."""

from __future__ import annotations

import numpy as np

from ..core.status import ERROR, OK, Status
from .scenario import Scenario

__all__ = ["fault_report_samples", "fault_statuses"]


def fault_statuses(scenario: Scenario, t: float) -> list[Status]:
    """One status per fault: ERROR while active, OK before it starts or after it ends."""
    out = []
    for f in scenario.faults:
        active = t >= f.start and (f.end is None or t < f.end)
        values = [("type", f.kind), ("start", f"{scenario.start_time + f.start:.9f}"),
                  ("magnitude", f"{f.magnitude:.9g}"),
                  ("end", "never" if f.end is None else f"{scenario.start_time + f.end:.9f}")]
        out.append(Status(ERROR if active else OK, f"simulator: {f.sensor}",
                    f"{f.kind} fault {'active' if active else 'inactive'}", f.sensor, values))
    return out


def fault_report_samples(scenario: Scenario, t: np.ndarray) -> list[int]:
    """The samples at which sim/faults is sent: about once a second and at every fault
    start (none without faults). Shared by `simulate` and `simulator_node`."""
    if not scenario.faults:
        return []
    fault_times = sorted({f.start for f in scenario.faults})
    next_fault = 0
    next_second = 0.0
    out = []
    for j, tj in enumerate(t.tolist()):
        starts_now = next_fault < len(fault_times) and tj >= fault_times[next_fault]
        if tj >= next_second or starts_now:
            out.append(j)
            next_second = np.floor(tj) + 1.0
            while next_fault < len(fault_times) and tj >= fault_times[next_fault]:
                next_fault += 1
    return out
