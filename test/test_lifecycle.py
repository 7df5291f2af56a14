"""fdi_node as a managed (lifecycle) node, driven through its lifecycle services over real
DDS as a navigation stack's lifecycle manager drives it."""

from __future__ import annotations

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import isolated_context, spin_until
from sensor_msgs.msg import Imu, JointState

from helpers import SIGMA, geometry_params, run_sim
from skewed_imu_fdi.core.geometry import Geometry, dodecahedron6
from skewed_imu_fdi.nodes.fdi_node import FdiLifecycleNode

T0 = 1_700_000_000


def test_configure_activate_deactivate_cleanup(ros_domain_id: int) -> None:
    ids, H = dodecahedron6()
    sim = run_sim(Geometry.from_parameters(ids, H.ravel()), seed=5, duration=3.0)
    with isolated_context(ros_domain_id) as ctx:
        # noise_stddev missing: configure must fail and say why
        params = geometry_params("dodecahedron6")
        fdi = FdiLifecycleNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        manager = Node("lifecycle_manager", context=ctx)
        change = manager.create_client(ChangeState, "fdi_node/change_state")
        get = manager.create_client(GetState, "fdi_node/get_state")
        rates: list[Imu] = []
        manager.create_subscription(Imu, "fdi/imu", rates.append,
                                    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        pub = manager.create_publisher(JointState, "imu_array/rates",
                                       QoSProfile(depth=1000,
                                                  reliability=ReliabilityPolicy.RELIABLE))
        executor = SingleThreadedExecutor(context=ctx)
        for node in (fdi, manager):
            executor.add_node(node)
        sent = [0]

        def call(client, request):  # noqa: ANN001, ANN202
            future = client.call_async(request)
            spin_until(executor, future.done, 10.0, f"{client.srv_name}")
            return future.result()

        def transition(tid: int) -> bool:
            return call(change, ChangeState.Request(transition=Transition(id=tid))).success

        def state() -> str:
            return call(get, GetState.Request()).current_state.label

        def feed(count: int) -> None:
            for _ in range(count):
                j = sent[0]
                msg = JointState()
                msg.header.stamp.sec = T0 + j // 200
                msg.header.stamp.nanosec = (j % 200) * 5_000_000
                msg.name = list(ids)
                msg.velocity = [float(v) for v in sim.readings[j]]
                pub.publish(msg)
                sent[0] += 1
            executor.spin_once(timeout_sec=0.0)

        try:
            spin_until(executor, lambda: change.service_is_ready() and get.service_is_ready(),
                       10.0, "the lifecycle services")
            assert state() == "unconfigured"
            assert not transition(Transition.TRANSITION_CONFIGURE)
            assert state() == "unconfigured" and fdi.engine is None
            fdi.set_parameters([Parameter("noise_stddev", value=SIGMA)])
            assert transition(Transition.TRANSITION_CONFIGURE)
            assert state() == "inactive" and fdi.engine is not None
            refused = fdi.set_parameters([Parameter("noise_stddev", value=2 * SIGMA)])[0]
            assert not refused.successful and "once configured" in refused.reason
            assert pub.get_subscription_count() == 0  # not listening while inactive
            assert transition(Transition.TRANSITION_ACTIVATE) and state() == "active"
            spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0,
                       "the subscription")
            feed(200)
            spin_until(executor, lambda: fdi.engine.sample + 1 == 200 and len(rates) == 200,
                       10.0, "200 epochs through the active node")
            assert transition(Transition.TRANSITION_DEACTIVATE) and state() == "inactive"
            feed(100)  # nobody listens: nothing is processed
            for _ in range(50):
                executor.spin_once(timeout_sec=0.01)
            assert fdi.engine.sample + 1 == 200
            assert transition(Transition.TRANSITION_ACTIVATE)
            spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0,
                       "the subscription again")
            sent[0] = 300
            feed(100)
            spin_until(executor, lambda: fdi.engine.sample + 1 == 300, 10.0,
                       "the engine going on from its state")
            assert not fdi.engine.events
            assert transition(Transition.TRANSITION_DEACTIVATE)
            assert transition(Transition.TRANSITION_CLEANUP) and state() == "unconfigured"
            assert fdi.engine is None
        finally:
            for node in (fdi, manager):
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()


def test_maintenance_while_inactive_cleanup_and_a_failed_configure(ros_domain_id: int) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy

    params = {**geometry_params("dodecahedron6"), "noise_stddev": SIGMA,
              "excluded_sensors": ["gyro_6"], "stale_timeout": 0.1}
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiLifecycleNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        states: list[DiagnosticArray] = []
        watcher = Node("watcher", context=ctx)
        watcher.create_subscription(DiagnosticArray, "fdi/fault_state", states.append,
                                    QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                               durability=DurabilityPolicy.TRANSIENT_LOCAL))
        executor = SingleThreadedExecutor(context=ctx)
        for node in (fdi, watcher):
            executor.add_node(node)
        try:
            assert fdi.trigger_configure() == TransitionCallbackReturn.SUCCESS
            # maintenance on a configured, inactive node: taken, no crash
            ok = fdi.set_parameters([Parameter("excluded_sensors", value=["gyro_6", "gyro_3"])])
            assert ok[0].successful and fdi.engine.excluded_ids == ["gyro_3", "gyro_6"]
            # its publishers are lifecycle ones: nothing goes out while inactive
            spin_until(executor, lambda: watcher.count_publishers("fdi/fault_state") == 1,
                       10.0, "the fault state's publisher")
            for _ in range(30):
                executor.spin_once(timeout_sec=0.01)
            assert states == []
            fdi.trigger_activate()
            # on activation the latched state goes out, the exclusions made while inactive
            spin_until(executor, lambda: states, 10.0, "the fault state on activation")
            excluded = [kv.value for st in states[0].status if st.name == "array"
                        for kv in st.values if kv.key == "excluded"]
            assert excluded == ["gyro_3 gyro_6"]
            # no input: the latched state says so (every sensor stale, the array STALE)
            spin_until(executor, lambda: states and {
                st.name: st.level for st in states[-1].status}.get("array") in (3, b"\x03"),
                10.0, "a stale fault state")
            fdi.trigger_deactivate()
            # inactive: the latched state is STALE and says why, not a redundancy mode
            spin_until(executor, lambda: [st.message for st in states[-1].status
                                          if st.name == "array"] == [
                "stale: inactive: the node takes no input until it is activated"],
                10.0, "the inactive fault state")
            fdi.trigger_cleanup()
            # what the user gave, not this run's exclusions, for the next configure
            assert list(fdi.get_parameter("excluded_sensors").value) == ["gyro_6", "gyro_3"]
            # a configure with other sensors (and their exclusions) after a cleanup
            ids = [f"g{i}" for i in range(1, 7)]
            fdi.set_parameters([Parameter("sensor_ids", value=ids),
                                Parameter("excluded_sensors", value=["g2"])])
            assert fdi.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert fdi.engine.sensor_ids == tuple(ids) and fdi.engine.excluded_ids == ["g2"]
            fdi.trigger_cleanup()
            # a configure that fails, then the lifecycle manager shuts the node down
            fdi.set_parameters([Parameter("sensor_ids", value=ids[:4])])
            assert fdi.trigger_configure() == TransitionCallbackReturn.FAILURE
            assert fdi.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
            assert fdi._state_machine.current_state[1] == "finalized"
        finally:
            for node in (fdi, watcher):
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
