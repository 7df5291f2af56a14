"""The fault state a program reads, and controls, live: fdi/fault_state (latched) over real
DDS, a gyro excluded by hand and readmitted through fdi_node's parameter service."""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import isolated_context, spin_until
from sensor_msgs.msg import JointState

from helpers import SIGMA, geometry_params, run_sim
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.geometry import Geometry, dodecahedron6
from skewed_imu_fdi.nodes.fdi_node import FdiNode
from skewed_imu_fdi.outputs.fault_state import FAULT_STATE_TOPIC, fault_state_statuses
from skewed_imu_fdi.outputs.fdi_outputs import statistics_statuses
from skewed_imu_fdi.outputs.reporting import diagnostic_statuses
from skewed_imu_fdi.sim.sensor_model import Fault, Motion, SensorErrors, Simulation, simulate

T0 = 1_700_000_000
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def state(msg: DiagnosticArray) -> dict[str, tuple[int, dict[str, str]]]:
    return {st.name: (st.level if isinstance(st.level, int) else ord(st.level),
                      {kv.key: kv.value for kv in st.values}) for st in msg.status}


def test_the_statuses_hold_values_not_prose() -> None:
    config = FdiConfig.from_parameters({**geometry_params("dodecahedron6"),
                                        "noise_stddev": SIGMA})
    engine = FdiEngine(config)
    sim = run_sim(Geometry.from_parameters(*dodecahedron6()),
                  [Fault("gyro_4", "bias", 0.5, 40 * SIGMA)], seed=3, duration=1.5)
    for j in range(sim.t.size):
        engine.step_array(T0 * 10**9 + j * 5_000_000, sim.readings[j])
    got = {s.name: s for s in fault_state_statuses(engine.status(), config)}
    assert got["gyro_4"].level == 2 and dict(got["gyro_4"].values) == {
        "state": "excluded", "group": "gyro_4", "excluded_by": "isolated"}
    assert dict(got["gyro_1"].values)["state"] == "healthy" and got["gyro_1"].level == 0
    array = dict(got["array"].values)
    assert array["redundancy_mode"] == "single_isolation" and array["healthy"] == "5"
    assert array["excluded"] == "gyro_4" and array["last_event_kind"] == "isolated"
    assert array["last_event_sensors"] == "gyro_4" and int(array["last_event_stamp_ns"]) > 0


def test_groups_have_a_state_of_their_own() -> None:
    from skewed_imu_fdi.core.imu_array import ImuArrayGeometry

    g = ImuArrayGeometry.from_parameters(["a", "b", "c"], [0, 0, 0, 1] + [
        0.3535533905932738, 0.3535533905932738, 0.1464466094067262, 0.8535533905932737,
        -0.2705980500730985, 0.6532814824381882, 0.2705980500730985, 0.6532814824381883])
    config = FdiConfig.from_parameters({**g.parameters(), "noise_stddev": 1e-3})
    engine = FdiEngine(config)
    engine.exclude_by_hand(["b/y"])
    got = {s.name: s for s in fault_state_statuses(engine.status(), config)}
    assert dict(got["group:b"].values) == {"state": "degraded", "healthy": "2",
                                           "sensors": "b/x b/y b/z"}
    assert got["group:b"].level == 2 and dict(got["group:a"].values)["state"] == "healthy"
    assert dict(got["b/y"].values)["excluded_by"] == "by_hand"


class Feeder(Node):
    def __init__(self, context, sim: Simulation | None = None) -> None:  # noqa: ANN001
        super().__init__("feeder", context=context)
        self.pub = self.create_publisher(JointState, "imu_array/rates", QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        ids, H = dodecahedron6()
        self.ids = ids
        self.sim = sim or run_sim(Geometry.from_parameters(ids, H.ravel()), seed=8,
                                  duration=3.0)
        self.j = 0

    def publish(self, count: int) -> None:
        for _ in range(count):
            j = self.j
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = T0 + j // 200, (j % 200) * 5_000_000
            msg.name = list(self.ids)
            msg.velocity = [float(v) for v in self.sim.readings[j]]
            self.pub.publish(msg)
            self.j += 1


def test_exclude_by_hand_and_readmit_live(ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in {**geometry_params("dodecahedron6"),
                                               "noise_stddev": SIGMA,
                                               "excluded_sensors": ["gyro_6"]}.items()])
        feeder = Feeder(ctx)
        operator = Node("operator", context=ctx)
        states: list[DiagnosticArray] = []
        client = AsyncParameterClient(operator, "fdi_node")
        executor = SingleThreadedExecutor(context=ctx)
        for node in (fdi, feeder, operator):
            executor.add_node(node)

        def set_excluded(ids: list[str]):  # noqa: ANN202
            future = client.set_parameters([Parameter("excluded_sensors", value=ids)])
            spin_until(executor, future.done, 10.0, "the parameter service")
            return future.result().results[0]

        try:
            spin_until(executor, lambda: feeder.pub.get_subscription_count() > 0
                       and client.services_are_ready(), 10.0, "fdi_node and its services")
            feeder.publish(200)
            spin_until(executor, lambda: fdi.engine.sample + 1 == 200, 10.0, "200 epochs")
            # a program that starts now reads the state at once (latched)
            operator.create_subscription(DiagnosticArray, FAULT_STATE_TOPIC, states.append,
                                         LATCHED)
            spin_until(executor, lambda: states, 10.0, "the latched fault state")
            first = state(states[-1])
            assert first["gyro_6"][1]["excluded_by"] == "by_hand"
            assert first["array"][1]["redundancy_mode"] == "single_isolation"

            bad = set_excluded(["gyro_6", "gyro_9"])
            assert not bad.successful and "gyro_9" in bad.reason
            assert fdi.engine.excluded_ids == ["gyro_6"]

            assert set_excluded(["gyro_2"]).successful  # gyro_6 back, gyro_2 out
            spin_until(executor, lambda: state(states[-1])["gyro_2"][0] == 2, 10.0,
                       "gyro_2 excluded in the fault state")
            assert fdi.engine.excluded_ids == ["gyro_2"]
            assert state(states[-1])["gyro_6"][1]["state"] == "healthy"
            feeder.publish(200)
            spin_until(executor, lambda: fdi.engine.sample + 1 == 400, 10.0, "400 epochs")
            assert set_excluded([]).successful  # all back
            feeder.publish(200)
            spin_until(executor, lambda: fdi.engine.sample + 1 == 600, 10.0, "600 epochs")
            spin_until(executor, lambda: state(states[-1])["array"][1]["healthy"] == "6",
                       10.0, "six healthy in the fault state")
            get = client.get_parameters(["excluded_sensors"])
            spin_until(executor, get.done, 10.0, "get_parameters")
            assert list(get.result().values[0].string_array_value) == []
        finally:
            for node in (fdi, feeder, operator):
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
    assert not fdi.engine.events  # healthy data: no event, through every change
    assert np.all([s == "healthy" for s in fdi.engine.states])


#: error priors: the compensation filter runs
COMP = {"misalignment_stddev": 1e-4, "scale_factor_stddev": 1e-4, "bias_stddev": 3 * SIGMA}


def test_an_isolated_gyro_readmitted_live_restarts_its_compensation(ros_domain_id: int
                                                                    ) -> None:
    """gyro_3 fails and fdi_node isolates it; it is replaced (its fault ends) and an
    operator readmits it through the parameter: its compensation states are restarted at
    their priors at once, the others' kept, and it is healthy and used again."""
    ids, H = dodecahedron6()
    geo = Geometry.from_parameters(ids, H.ravel())
    sim = simulate(geo, rate_hz=200.0, duration=4.0, noise_stddev=SIGMA,
                   errors=SensorErrors.draw(6, np.random.default_rng(31), COMP[
                       "misalignment_stddev"], COMP["scale_factor_stddev"],
                       COMP["bias_stddev"]),
                   motion=Motion("sinusoid", amplitude=(0.5, 0.3, 0.2),
                                 frequency=(0.4, 0.3, 0.2)),
                   faults=[Fault("gyro_3", "bias", 0.5, 40 * SIGMA, end=1.5)],
                   rng=np.random.default_rng(32))
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in {**geometry_params("dodecahedron6"),
                                               "noise_stddev": SIGMA, **COMP}.items()])
        feeder = Feeder(ctx, sim)
        operator = Node("operator", context=ctx)
        client = AsyncParameterClient(operator, "fdi_node")
        executor = SingleThreadedExecutor(context=ctx)
        for node in (fdi, feeder, operator):
            executor.add_node(node)
        try:
            spin_until(executor, lambda: feeder.pub.get_subscription_count() > 0
                       and client.services_are_ready(), 10.0, "fdi_node and its services")
            feeder.publish(400)  # to 2 s: the fault came and went, gyro_3 is out
            spin_until(executor, lambda: fdi.engine.sample + 1 == 400, 10.0, "400 epochs")
            assert fdi.engine.excluded_ids == ["gyro_3"]
            fdi.engine.status()  # (the engine runs the last epoch's update when asked)
            flt = fdi.engine.filter
            assert flt is not None
            own = np.flatnonzero(flt.layout.owner == 2)
            others = np.flatnonzero(flt.layout.owner != 2)
            learnt = flt.P[np.ix_(own, own)].copy()
            assert np.trace(learnt) < 0.9 * np.sum(flt.layout.P0[own])  # it had learnt
            kept = flt.P[np.ix_(others, others)].copy()
            future = client.set_parameters([Parameter("excluded_sensors", value=[])])
            spin_until(executor, future.done, 10.0, "the parameter service")
            assert future.result().results[0].successful
            assert fdi.engine.excluded_ids == [] and fdi.engine.states[2] == "healthy"
            np.testing.assert_array_equal(flt.x[own], 0.0)
            np.testing.assert_array_equal(flt.P[np.ix_(own, own)], np.diag(flt.layout.P0[own]))
            np.testing.assert_array_equal(flt.P[np.ix_(own, others)], 0.0)
            np.testing.assert_array_equal(flt.P[np.ix_(others, others)], kept)
            feeder.publish(400)
            spin_until(executor, lambda: fdi.engine.sample + 1 == 800, 10.0, "800 epochs")
        finally:
            for node in (fdi, feeder, operator):
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
    # used again and healthy: no new isolation after the readmission
    assert fdi.engine.excluded_ids == []
    assert [e.sensors for e in fdi.engine.events if e.kind == "isolated"] == [("gyro_3",)]
    assert 2 in fdi.engine.active


def test_the_values_read_as_ros_writes_them_in_detection_only() -> None:
    """Booleans true/false, lists space-separated, and no threshold for a test the
    redundancy mode does not run (four gyros left: detection only)."""
    config = FdiConfig.from_parameters({**geometry_params("dodecahedron6"),
                                        "noise_stddev": SIGMA})
    engine = FdiEngine(config)
    assert engine.exclude_by_hand(["gyro_5", "gyro_6"]) == ["gyro_5", "gyro_6"]
    sim = run_sim(Geometry.from_parameters(*dodecahedron6()), [], seed=4, duration=0.5)
    for j in range(sim.t.size):
        res = engine.step_array(T0 * 10**9 + j * 5_000_000, sim.readings[j])
    status = engine.status()
    assert status.mode == "detection_only"
    statuses = (diagnostic_statuses(status, config, "fdi_node")
                + statistics_statuses(config, "fdi_node", res))
    values = {(s.name, k): v for s in statuses for k, v in s.values}
    assert not [kv for kv, v in values.items() if v in ("yes", "no", "inf") or ", " in v]
    assert values[("fdi_node: array", "fault detected")] == "false"
    assert values[("fdi_node: array", "excluded")] == "gyro_5 gyro_6"
    gyro_1 = {k: v for (name, k), v in values.items() if name.endswith("gyro_1")
              and "leave" not in name}
    assert gyro_1["test without this sensor"] == "none in detection_only"
    assert "threshold without this sensor" not in gyro_1
    untested = [s for s in statuses if s.message.endswith("not run in detection_only")]
    assert untested and all(dict(s.values).get("threshold", "") == "" for s in untested)
