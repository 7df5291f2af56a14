"""The FDI's outputs for one epoch, shared by `fdi_node` (publishing) and `replay` (writing a
bag), so that a live run and a replayed bag emit the same messages, byte for byte.

Per engine result: the reconfigured rate as ``sensor_msgs/Imu`` on ``fdi/imu`` whenever the
engine gives one, and ``/diagnostics`` when the :class:`~.reporting.DiagnosticsSchedule` says
so (every period of stamp time, and at once on an event).

A *sink* is what :class:`~.bagio.BagWriter` is: ``write(topic, stamp_ns, message)`` for a
`rosbags` message and, where it has one, the faster ``write_imu(topic, stamp_ns, frame_id,
rate, covariance)`` that makes the same bytes without building the message. fdi_node's sink
publishes instead of writing.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from .bagio import diagnostic_array, imu
from .core.engine import FdiEngine, StepResult
from .reporting import DiagnosticsSchedule, diagnostic_statuses

IMU_TOPIC = "fdi/imu"
DIAGNOSTICS_TOPIC = "/diagnostics"


class Sink(Protocol):
    """Where the outputs go (a BagWriter, or fdi_node's publishers); an optional
    ``write_imu`` is used for the rate when present."""

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None: ...


def diagnostics_message(
    engine: FdiEngine,
    node_name: str,
    stamp_ns: int,
    *,
    stale: frozenset[int] = frozenset(),
    input_problem: str = "",
) -> Any:
    """``diagnostic_msgs/DiagnosticArray`` of the engine's current state."""
    statuses = diagnostic_statuses(engine, node_name, stale=stale, input_problem=input_problem)
    return diagnostic_array(stamp_ns, [tuple(vars(s).values()) for s in statuses])


class FdiOutputs:
    """Turns each :class:`StepResult` into the messages of ``fdi/imu`` and ``/diagnostics``."""

    def __init__(
        self, engine: FdiEngine, node_name: str, sink: Sink, diagnostics_rate: float = 10.0
    ) -> None:
        self.engine = engine
        self.node_name = node_name
        self.sink = sink
        self.frame_id = engine.config.frame_id
        self.schedule = DiagnosticsSchedule(diagnostics_rate)
        self._write_imu = getattr(sink, "write_imu", None)

    def set_diagnostics_rate(self, rate_hz: float) -> None:
        """Change the period; the next epoch publishes at once."""
        self.schedule = DiagnosticsSchedule(rate_hz)

    def epoch(self, res: StepResult, *, stale: frozenset[int] = frozenset()) -> bool:
        """Emit one epoch's outputs; returns whether diagnostics were emitted.

        A rejected epoch's reason is shown in the array status of the diagnostics emitted with
        it (the per-kind counts of rejected epochs are always there).
        """
        if res.rate is not None and res.rate_covariance is not None:
            self.rate(res.stamp_ns, res.rate, res.rate_covariance)
        if self.schedule.due(res.stamp_ns, bool(res.events)):
            self.diagnostics(res.stamp_ns, stale=stale, input_problem=res.reason)
            return True
        return False

    def rate(self, stamp_ns: int, rate: np.ndarray, covariance: np.ndarray) -> None:
        """Emit one ``fdi/imu`` message."""
        if self._write_imu is not None:
            self._write_imu(IMU_TOPIC, stamp_ns, self.frame_id, rate, covariance.ravel())
        else:
            self.sink.write(IMU_TOPIC, stamp_ns, imu(stamp_ns, self.frame_id, rate,
                                                     covariance.ravel()))

    def diagnostics(
        self, stamp_ns: int, *, stale: frozenset[int] = frozenset(), input_problem: str = ""
    ) -> None:
        """Emit diagnostics now (also outside the schedule: fdi_node's wall-clock timer)."""
        msg = diagnostics_message(
            self.engine, self.node_name, stamp_ns, stale=stale, input_problem=input_problem
        )
        self.sink.write(DIAGNOSTICS_TOPIC, stamp_ns, msg)
