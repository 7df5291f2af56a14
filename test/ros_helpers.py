"""Launch-free ROS test tools: an isolated rclpy context, parameters from a file, an observer
node that keeps what fdi_node and simulator_node publish, and waiting on conditions."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from skewed_imu_fdi.io.params import load_parameter_file

REPO_ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = REPO_ROOT / "config" / "scenarios"


@contextmanager
def isolated_context(domain_id: int) -> Iterator[Context]:
    """rclpy initialised in a context of its own (no signal handlers, own domain)."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


def overrides(path: Path, node_name: str, **extra: Any) -> list[Parameter]:
    """A parameter file's values for `node_name` as rclpy parameter overrides."""
    values = {**load_parameter_file(path, [node_name]), **extra}
    return [Parameter(k, value=v) for k, v in values.items()]


def stamp_ns(header: Any) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


@dataclass
class DiagSnapshot:
    """One DiagnosticArray: status name -> (level, message, key-values)."""

    stamp_ns: int
    statuses: dict[str, tuple[int, str, dict[str, str]]] = field(default_factory=dict)


class Observer(Node):
    """Subscribes to fdi/imu, /diagnostics, sim/truth and sim/faults; keeps every message."""

    def __init__(self, context: Context) -> None:
        super().__init__("test_observer", context=context)
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        self.rates: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.rate_stamps: list[int] = []
        self.truth: dict[int, np.ndarray] = {}
        self.diagnostics: list[DiagSnapshot] = []
        self.faults: list[DiagSnapshot] = []
        self.imu_frames: set[str] = set()
        self.imu_msgs: list[Imu] = []
        self.create_subscription(Imu, "fdi/imu", self._on_rate, qos)
        self.create_subscription(Imu, "sim/truth", self._on_truth, qos)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos)
        self.create_subscription(DiagnosticArray, "sim/faults", self._on_faults, qos)

    def _on_rate(self, msg: Imu) -> None:
        s = stamp_ns(msg.header)
        w = msg.angular_velocity
        self.rate_stamps.append(s)
        self.rates[s] = (np.array([w.x, w.y, w.z]),
                         np.array(msg.angular_velocity_covariance).reshape(3, 3))
        self.imu_frames.add(msg.header.frame_id)
        if len(self.imu_msgs) < 5:
            self.imu_msgs.append(msg)

    def _on_truth(self, msg: Imu) -> None:
        w = msg.angular_velocity
        self.truth[stamp_ns(msg.header)] = np.array([w.x, w.y, w.z])

    @staticmethod
    def _snapshot(msg: DiagnosticArray) -> DiagSnapshot:
        snap = DiagSnapshot(stamp_ns(msg.header))
        for st in msg.status:
            level = st.level if isinstance(st.level, int) else ord(st.level)
            snap.statuses[st.name] = (level, st.message, {kv.key: kv.value for kv in st.values})
        return snap

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.diagnostics.append(self._snapshot(msg))

    def _on_faults(self, msg: DiagnosticArray) -> None:
        self.faults.append(self._snapshot(msg))

    def last_snapshot(self, status: str = "fdi_node: array") -> DiagSnapshot | None:
        """The latest DiagnosticArray holding `status` (fdi_node's stamp-scheduled arrays
        hold 'fdi_node: array'; its latency status comes in arrays of its own)."""
        for snap in reversed(self.diagnostics):
            if status in snap.statuses:
                return snap
        return None

    def last_array(self, node_name: str = "fdi_node") -> dict[str, str]:
        """Key-values of the latest array summary ({} before the first)."""
        snap = self.last_snapshot(f"{node_name}: array")
        return {} if snap is None else snap.statuses[f"{node_name}: array"][2]


def spin_until(
    executor: SingleThreadedExecutor, condition: Callable[[], bool], timeout: float,
    what: str,
) -> None:
    """Spin until `condition()` holds; fail the test with `what` after `timeout` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        executor.spin_once(timeout_sec=0.02)
