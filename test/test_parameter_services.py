"""The nodes' parameter services as `ros2 param dump`, `ros2 param get` of several names and
`ros2 param list` use them: every declared parameter answers with a typed value, the
empty and the not-yet-given ones included."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from ros_helpers import SCENARIOS, isolated_context, overrides, spin_until

from helpers import geometry_params
from skewed_imu_fdi.nodes.fdi_node import FdiLifecycleNode, FdiNode
from skewed_imu_fdi.nodes.imu_array_adapter import ImuArrayAdapter
from skewed_imu_fdi.nodes.simulator_node import SimulatorNode

SIGMA = 1e-4
ADAPTER = {"imu_topics": ["imu/a", "imu/b", "imu/c"], "imu_names": ["a", "b", "c"],
           "imu_orientations": [0.0, 0.0, 0.0, 1.0] * 3, "noise_stddev": SIGMA}


def _call(node: Node, executor: SingleThreadedExecutor, srv_type: type, name: str,
          request: object) -> object:
    client = node.create_client(srv_type, name)
    spin_until(executor, client.service_is_ready, 10.0, f"{name} to come up")
    future = client.call_async(request)
    spin_until(executor, future.done, 10.0, f"{name} to answer")
    return future.result()


def dump(ctx: object, target: Node) -> dict[str, object]:
    """What `ros2 param dump` asks the node: the names it lists, then all their values in
    one request."""
    client = Node("param_client", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(target)
    executor.add_node(client)
    try:
        base = f"/{target.get_name()}"
        names = _call(client, executor, ListParameters, f"{base}/list_parameters",
                      ListParameters.Request()).result.names
        values = _call(client, executor, GetParameters, f"{base}/get_parameters",
                       GetParameters.Request(names=list(names))).values
        assert len(values) == len(names), "the get service answered nothing"
        return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}
    finally:
        executor.remove_node(target)
        client.destroy_node()


def _fdi(ctx: object) -> Node:
    return FdiNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in
        {**geometry_params("dodecahedron6"), "noise_stddev": SIGMA}.items()])


def _lifecycle_unconfigured(ctx: object) -> Node:
    return FdiLifecycleNode(context=ctx)  # nothing given yet: the required ones wait


def _adapter(ctx: object) -> Node:
    return ImuArrayAdapter(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in ADAPTER.items()])


def _simulator(ctx: object) -> Node:
    return SimulatorNode(context=ctx, parameter_overrides=overrides(
        SCENARIOS / "healthy_dodecahedron6.yaml", "simulator_node", duration=0.05))


@pytest.mark.parametrize("make", [_fdi, _lifecycle_unconfigured, _adapter, _simulator],
                         ids=["fdi_node", "fdi_lifecycle_node", "imu_array_adapter",
                              "simulator_node"])
def test_every_declared_parameter_answers_with_a_value(ros_domain_id: int,
                                                       make: Callable[[object], Node]
                                                       ) -> None:
    with isolated_context(ros_domain_id) as ctx:
        node = make(ctx)
        try:
            declared = set(node._parameters)  # what the node declared, use_sim_time included
            got = dump(ctx, node)
            assert set(got) == declared
            for name in declared:
                assert node.describe_parameter(name).type != ParameterType.PARAMETER_NOT_SET
        finally:
            node.destroy_node()
    if make is _fdi:
        assert got["sensor_groups"] == [] and got["design_rate_stddev"] == []
        assert got["excluded_sensors"] == [] and got["noise_stddev"] == SIGMA
    if make is _lifecycle_unconfigured:
        assert got["sensor_ids"] == [] and math.isnan(got["noise_stddev"])


def test_a_required_parameter_is_refused_until_given_and_read_only_after(
        ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        node = FdiLifecycleNode(context=ctx)
        try:
            [res] = node.set_parameters([Parameter("noise_stddev", value=-1.0)])
            assert not res.successful and "noise_stddev" in res.reason
            [res] = node.set_parameters([Parameter("noise_stddev", value=SIGMA)])
            assert res.successful
            ids = [f"g{i}" for i in range(6)]
            [res] = node.set_parameters([Parameter("sensor_ids", value=ids)])
            assert res.successful and list(node.get_parameter("sensor_ids").value) == ids
        finally:
            node.destroy_node()
    with isolated_context(ros_domain_id) as ctx:
        node = _fdi(ctx)
        try:
            assert node.describe_parameter("sensor_groups").read_only
            [res] = node.set_parameters([Parameter("sensor_groups", value=["a"] * 6)])
            assert not res.successful
        finally:
            node.destroy_node()
