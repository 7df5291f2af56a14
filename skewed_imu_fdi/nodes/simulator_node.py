"""simulator_node: publishes the skewed gyro readings of a scenario, live.

    ros2 run skewed_imu_fdi simulator_node --ros-args --params-file SCENARIO.yaml

The run comes from :meth:`Scenario.run` (the sensor and fault model of ``simulate``) and is
published at the scenario's rate: ``imu_array/rates`` (sensor_msgs/JointState), the true
body rate on ``sim/truth`` (sensor_msgs/Imu) and the injected faults on ``sim/faults``
(diagnostic_msgs/DiagnosticArray, about once a second and at every fault start). The
messages are the bytes ``simulate`` writes, stamped from this node's clock: the first epoch
at the clock's time when publishing starts, epoch j exactly j/rate_hz later. When the
duration ends the node stops publishing and exits with status 0.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from ..core.config import SHARED_PARAMETERS
from ..io.bags import diagnostic_array, joint_state
from ..sim.fault_reports import fault_report_samples, fault_statuses
from ..sim.imu_streams import arrivals
from ..sim.scenario import SCENARIO_PARAMETERS, Scenario
from ..topics import FAULTS_TOPIC, RATES_TOPIC, TRUTH_TOPIC
from .common import (
    cdr,
    imu_cdr,
    params_file_dir,
    run_node,
    usage,
    wants_help,
    warm_up_serializers,
)
from .params import declare, unknown_overrides
from .specs import (
    SIMULATOR_NODE_PARAMETERS,
    read_elsewhere,
)

NODE_NAME = "simulator_node"
ACK_TIMEOUT = 5.0  # s


class SimulatorNode(Node):
    """Precomputes a scenario, then publishes it on a wall-clock schedule from a thread."""

    def __init__(
        self, node_name: str = NODE_NAME, *, params_dir: Path | None = None, **kwargs: Any
    ) -> None:
        super().__init__(node_name, **kwargs)
        values = declare(self, SHARED_PARAMETERS + SCENARIO_PARAMETERS + SIMULATOR_NODE_PARAMETERS)
        own = {s.name: values.pop(s.name, s.default) for s in SIMULATOR_NODE_PARAMETERS}
        self.scenario, warnings = Scenario.from_parameters(values, base_dir=params_dir)
        log = self.get_logger()
        for w in warnings:
            log.warning(w)
        #: parameters given that no executable of the package takes (a typo), ignored
        self.ignored_parameters = unknown_overrides(self, read_elsewhere("simulator_node"))
        for name in self.ignored_parameters:
            log.warning(f"unknown parameter '{name}' ignored")
        self.wait_for_subscribers = int(own["wait_for_subscribers"])
        self.wait_for_sim_topics = bool(own["wait_for_sim_topics"])
        self.wait_timeout = float(own["wait_timeout"])
        self.exit_when_done = bool(own["exit_when_done"])

        self.sim = self.scenario.run()
        self.offsets_ns = np.round(self.sim.t * 1e9).astype(np.int64)
        self.reports = set(fault_report_samples(self.scenario, self.sim.t))
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=int(own["qos_depth"]),
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        self.streams = None if self.scenario.imus is None else self.scenario.imu_streams(self.sim)
        if self.streams is None:
            self.rates_pub = self.create_publisher(JointState, RATES_TOPIC, qos)
        else:  # an array of 3-axis IMUs: each on its own topic, as its driver publishes
            self.imu_pubs = [self.create_publisher(Imu, st.topic, qos) for st in self.streams]
            self.rates_pub = self.imu_pubs[0]  # what wait_for_subscribers counts
        self.truth_pub = self.create_publisher(Imu, TRUTH_TOPIC, qos)
        self.faults_pub = self.create_publisher(DiagnosticArray, FAULTS_TOPIC, 10)

        t = self.sim.t[0] if len(self.sim.t) else 0.0
        warm_up_serializers(
            joint_state(1, self.scenario.frame_id, list(self.scenario.geometry.sensor_ids),
                        self.sim.readings[0] if len(self.sim.t) else np.zeros(0)),
            diagnostic_array(1, fault_statuses(self.scenario, t)))
        self.published = 0
        self.max_late = 0.0
        self.start_ns: int | None = None
        self.done = threading.Event()  # set when the run has ended (or was stopped)
        self._stop = threading.Event()
        sc = self.scenario
        log.info(
            f"{sc.geometry.n} gyros, {len(self.sim.t)} epochs at {sc.rate_hz:g} Hz "
            f"({sc.duration:g} s), faults: "
            + (", ".join(f"{f.kind} on {f.sensor} at {f.start:g} s" for f in sc.faults)
               or "none")
        )
        self._thread = threading.Thread(target=self._run, name="simulator", daemon=True)
        self._thread.start()

    @property
    def epochs(self) -> int:
        return int(self.sim.t.size)

    def finished(self) -> bool:
        """True once the run is over and the node should exit."""
        return self.done.is_set() and self.exit_when_done

    # ------------------------------------------------------------------------- publishing
    def _subscribers_ready(self) -> bool:
        if self.rates_pub.get_subscription_count() < self.wait_for_subscribers:
            return False
        return not self.wait_for_sim_topics or (
            self.truth_pub.get_subscription_count() >= 1
            and self.faults_pub.get_subscription_count() >= 1
        )

    def _wait_for_subscribers(self) -> None:
        if self.wait_for_subscribers <= 0:
            return
        deadline = time.monotonic() + self.wait_timeout
        while not self._subscribers_ready():
            if self._stop.is_set():
                return
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f"starting without all subscribers after {self.wait_timeout:g} s: "
                    f"{RATES_TOPIC} has {self.rates_pub.get_subscription_count()} of "
                    f"{self.wait_for_subscribers}, {TRUTH_TOPIC} "
                    f"{self.truth_pub.get_subscription_count()}, {FAULTS_TOPIC} "
                    f"{self.faults_pub.get_subscription_count()}"
                )
                return
            time.sleep(0.01)

    def _run(self) -> None:
        try:
            self._wait_for_subscribers()
            if not self._stop.is_set():
                if self.streams is None:
                    self._publish_all()
                else:
                    self._publish_imus()
        except Exception:
            if self.context.ok() and not self._stop.is_set():
                raise
            # shut down while publishing (Ctrl-C, SIGTERM): nothing more to send
        finally:
            self.done.set()

    def _wait_until(self, when: float) -> bool:
        """Sleep until `when` (time.monotonic()); when late, go on at once (catching up)
        and keep how late in max_late. False if the node is stopping."""
        while True:
            delay = when - time.monotonic()
            if delay <= 0 or self._stop.is_set():
                break
            time.sleep(min(delay, 0.05))
        if self._stop.is_set():
            return False
        self.max_late = max(self.max_late, -delay)
        return True

    def _publish_imus(self) -> None:
        """An IMU scenario: every IMU's samples at their time (their stamps' offsets from
        the run's start, jitter included), and the truth at the fastest IMU's rate."""
        sc = self.scenario
        assert self.streams is not None and sc.imus is not None
        start0 = int(round(sc.start_time * 1e9))
        every = min(sc.imus.steps)
        items = [(s - start0, 0, i, j) for s, i, j in arrivals(self.streams)]
        items += [(int(o), 1, -1, j) for j, o in enumerate(self.offsets_ns.tolist())
                  if j % every == 0]
        items += [(int(self.offsets_ns[j]), 2, -1, j) for j in self.reports]
        items.sort()
        zero_cov = np.zeros(9)
        start_ns = self.get_clock().now().nanoseconds
        t0 = time.monotonic()
        self.start_ns = start_ns
        live = dataclasses.replace(sc, start_time=start_ns / 1e9)  # fault starts as stamps
        self.get_logger().info(f"publishing {len(items)} samples of {len(self.streams)} IMUs "
                               f"from {start_ns * 1e-9:.3f} s")
        for offset, kind, i, j in items:
            if not self._wait_until(t0 + offset * 1e-9):
                break
            ns = start_ns + max(offset, 0)
            if kind == 0:
                st = self.streams[i]
                self.imu_pubs[i].publish(imu_cdr(ns, st.name, st.rates[j], zero_cov))
            elif kind == 2:
                self.faults_pub.publish(cdr(diagnostic_array(
                    ns, fault_statuses(live, float(self.sim.t[j])))))
            else:
                self.truth_pub.publish(imu_cdr(ns, sc.frame_id, self.sim.truth[j], zero_cov))
                self.published += 1
        self.get_logger().info(f"published the IMUs' samples in {time.monotonic() - t0:.2f} s")
        self._wait_acked((*self.imu_pubs, self.truth_pub, self.faults_pub))

    def _publish_all(self) -> None:
        """Publish epoch j at t0 + t_j of wall time; when late, publish at once (catching up)
        instead of skipping, so every epoch goes out and the stamps stay exact."""
        sc = self.scenario
        sim = self.sim
        ids = list(sc.geometry.sensor_ids)
        frame = sc.frame_id
        zero_cov = np.zeros(9)
        start_ns = self.get_clock().now().nanoseconds
        t0 = time.monotonic()
        self.start_ns = start_ns
        live = dataclasses.replace(sc, start_time=start_ns / 1e9)  # fault starts as stamps
        self.get_logger().info(f"publishing {self.epochs} epochs from {start_ns * 1e-9:.3f} s")
        t = sim.t.tolist()
        offsets = self.offsets_ns.tolist()
        for j in range(len(t)):
            if not self._wait_until(t0 + t[j]):
                break
            ns = start_ns + offsets[j]
            self.rates_pub.publish(cdr(joint_state(ns, frame, ids, sim.readings[j])))
            self.truth_pub.publish(imu_cdr(ns, frame, sim.truth[j], zero_cov))
            if j in self.reports:
                self.faults_pub.publish(cdr(diagnostic_array(ns, fault_statuses(live, t[j]))))
            self.published += 1
        elapsed = time.monotonic() - t0
        self.get_logger().info(
            f"published {self.published} of {self.epochs} epochs in {elapsed:.2f} s (at worst "
            f"{self.max_late * 1e3:.1f} ms behind schedule)"
        )
        self._wait_acked((self.rates_pub, self.truth_pub, self.faults_pub))

    def _wait_acked(self, pubs: Sequence[Any]) -> None:
        """A reliable subscriber (record) may still miss the last messages and need them
        again: the node stays until they are acknowledged. Fast DDS asks for
        acknowledgements with its heartbeat (every 3 s by default), so this can take that
        long."""
        deadline = time.monotonic() + ACK_TIMEOUT
        for pub in pubs:
            while not pub.wait_for_all_acked(Duration(seconds=0.1)):
                if self._stop.is_set():
                    return
                if time.monotonic() > deadline:
                    self.get_logger().warning(
                        f"{pub.topic_name}: not acknowledged by every reliable subscriber "
                        f"within {ACK_TIMEOUT:g} s"
                    )
                    break

    def finish(self) -> None:
        """Stop the publishing thread (at shutdown)."""
        self._stop.set()
        self._thread.join(timeout=5.0)

    def destroy_node(self) -> None:
        """Stop publishing before the publishers go (no publish on a destroyed handle)."""
        self.finish()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    if wants_help(args):
        print(usage(__doc__, [("shared parameters (the contract's)", SHARED_PARAMETERS),
                              ("the scenario's", SCENARIO_PARAMETERS),
                              ("simulator_node's own", SIMULATOR_NODE_PARAMETERS)]))
        return 0
    params_dir = params_file_dir(args)
    return run_node(
        NODE_NAME,
        lambda: SimulatorNode(params_dir=params_dir),
        args,
        until=lambda node: node.finished(),  # type: ignore[attr-defined]
    )


if __name__ == "__main__":
    sys.exit(main())
