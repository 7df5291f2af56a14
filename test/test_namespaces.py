"""Two robots on one network: fdi_node in /robot1 and /robot2 over real DDS, one /diagnostics.
Their statuses must stay apart (names qualified as diagnostic_updater's use_fqn qualifies
them, hardware ids by namespace), stamped from the node's clock, not from the data; input
stamped far from that clock is not timed from its stamps."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import isolated_context, spin_until
from sensor_msgs.msg import JointState

from helpers import SIGMA, geometry_params, run_sim
from skewed_imu_fdi.core.geometry import Geometry, dodecahedron6
from skewed_imu_fdi.nodes.fdi_node import FdiNode

OLD_T0 = 1_700_000_000  # s: November 2023, years from the node's clock
EPOCHS = 300


def fdi_parameters(**extra: object) -> list[Parameter]:
    values = {**geometry_params("dodecahedron6"), "noise_stddev": SIGMA,
              "diagnostics_rate": 50.0, "latency_status": True, **extra}
    return [Parameter(k, value=v) for k, v in values.items()]


class Feeder(Node):
    """Publishes a healthy dodecahedron run on NAMESPACE/imu_array/rates, old stamps."""

    def __init__(self, context, namespace: str) -> None:  # noqa: ANN001
        super().__init__("feeder", namespace=namespace, context=context)
        self.pub = self.create_publisher(JointState, "imu_array/rates",
                                         QoSProfile(depth=1000,
                                                    reliability=ReliabilityPolicy.RELIABLE))
        ids, H = dodecahedron6()
        self.ids = ids
        self.sim = run_sim(Geometry.from_parameters(ids, H.ravel()), seed=3,
                           duration=EPOCHS / 200.0)

    def publish(self, j: int) -> None:
        msg = JointState()
        msg.header.stamp.sec = OLD_T0 + j // 200
        msg.header.stamp.nanosec = (j % 200) * 5_000_000
        msg.header.frame_id = "imu_array"
        msg.name = list(self.ids)
        msg.velocity = [float(v) for v in self.sim.readings[j]]
        self.pub.publish(msg)


def test_two_robots_keep_their_diagnostics_apart(ros_domain_id: int) -> None:
    arrays: list[DiagnosticArray] = []
    with isolated_context(ros_domain_id) as ctx:
        # a long stale_timeout: the statuses read after the data stopped must not be stale
        fdis = [FdiNode(context=ctx, namespace=ns,
                        parameter_overrides=fdi_parameters(stale_timeout=120.0))
                for ns in ("robot1", "robot2")]
        feeders = [Feeder(ctx, ns) for ns in ("robot1", "robot2")]
        watcher = Node("watcher", context=ctx)
        watcher.create_subscription(DiagnosticArray, "/diagnostics", arrays.append,
                                    QoSProfile(depth=10000,
                                               reliability=ReliabilityPolicy.RELIABLE))
        executor = SingleThreadedExecutor(context=ctx)
        nodes = (*fdis, *feeders, watcher)
        for node in nodes:
            executor.add_node(node)
        try:
            spin_until(executor, lambda: all(f.pub.get_subscription_count() for f in feeders),
                       10.0, "fdi_node in each namespace")
            for j in range(EPOCHS):
                for f in feeders:
                    f.publish(j)
                executor.spin_once(timeout_sec=0.0)
            spin_until(executor, lambda: all(f.engine.sample + 1 == EPOCHS for f in fdis),
                       20.0, "every epoch at both nodes")
            # statuses published before the data came say "no data": read the arrays
            # that arrive after every epoch was processed
            done = len(arrays)
            names = lambda: {st.name for a in arrays[done:] for st in a.status}  # noqa: E731
            spin_until(executor, lambda: {f"/{ns}/fdi_node: {k}" for ns in ("robot1", "robot2")
                                          for k in ("latency", "gyro_1")} <= names(),
                       10.0, "both latency and gyro statuses after the data")
        finally:
            for node in nodes:
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()

    statuses = [(a.header.stamp, st) for a in arrays for st in a.status]
    by_name = {st.name: st for _, st in statuses}
    for ns in ("robot1", "robot2"):
        gyro = by_name[f"/{ns}/fdi_node: gyro_1"]
        assert gyro.hardware_id == f"{ns}/gyro_1" and gyro.level in (0, b"\x00")
        assert by_name[f"/{ns}/fdi_node: array"].hardware_id == f"{ns}/imu_array"
    assert not [n for n in by_name if n.startswith("fdi_node:")]  # nothing unqualified
    # the arrays are stamped from the node's clock (now), not from the 2023 data
    now = time.time()
    stamps = np.array([s.sec + s.nanosec * 1e-9 for s, _ in statuses])
    assert np.all(np.abs(stamps - now) < 120.0), (stamps.min(), stamps.max(), now)
    # the stamps are years away: only the processing is timed
    latency = by_name["/robot1/fdi_node: latency"]
    values = {kv.key: kv.value for kv in latency.values}
    assert "this clock" in latency.message and "take to fdi/imu" in latency.message
    assert all(values[k] in ("nan", "0") for k in values if k.startswith("since start: stamp")), \
        values
    for f in fdis:
        summary = f.sink.latency.summary()
        assert summary["stamp_to_publish"]["count"] == 0
        assert summary["take_to_publish"]["count"] == EPOCHS


@pytest.mark.parametrize("namespace", ["", "/"])
def test_the_root_namespace_keeps_the_contract_names(ros_domain_id: int,
                                                     namespace: str) -> None:
    with isolated_context(ros_domain_id) as ctx:
        node = FdiNode(context=ctx, namespace=namespace, parameter_overrides=fdi_parameters())
        try:
            assert node.status_prefix == "fdi_node" and node.hardware_prefix == ""
        finally:
            node.destroy_node()


def test_under_sim_time_the_first_arrays_carry_the_data_stamp(ros_domain_id: int) -> None:
    arrays: list[DiagnosticArray] = []
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=fdi_parameters(use_sim_time=True))
        feeder = Feeder(ctx, "/")
        watcher = Node("watcher", context=ctx)
        watcher.create_subscription(DiagnosticArray, "/diagnostics", arrays.append,
                                    QoSProfile(depth=1000,
                                               reliability=ReliabilityPolicy.RELIABLE))
        executor = SingleThreadedExecutor(context=ctx)
        for node in (fdi, feeder, watcher):
            executor.add_node(node)
        try:
            spin_until(executor, lambda: feeder.pub.get_subscription_count() > 0, 10.0,
                       "fdi_node")
            for j in range(50):
                feeder.publish(j)
                executor.spin_once(timeout_sec=0.0)
            spin_until(executor, lambda: any(st.name == "fdi_node: array"
                                             for a in arrays for st in a.status), 10.0,
                       "a diagnostics array")
        finally:
            for node in (fdi, feeder, watcher):
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
    fdi_arrays = [a for a in arrays if any(st.name == "fdi_node: array" for st in a.status)]
    # no /clock yet: the node's clock reads 0, and the data's stamp stands in
    assert all(a.header.stamp.sec >= OLD_T0 for a in fdi_arrays)
