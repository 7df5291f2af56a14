"""fdi_node's input and outputs: the QoS of its input, the publishers its outputs write
through (CDR bytes, with the latency of each fdi/imu), the latched fault state, the
excluded_sensors parameter, the node's own settings, and the warm-up that pays the first
calls of numpy's paths before the first epoch."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.event_handler import (
    PublisherEventCallbacks,
)
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from sensor_msgs.msg import Imu

from ..core.config import ConfigError
from ..core.engine import FdiConfig, FdiEngine
from ..core.status import Status
from ..io.bags import diagnostic_array
from ..outputs.fault_state import FAULT_STATE_TOPIC
from ..outputs.fdi_outputs import FdiOutputs, emit_epoch
from ..topics import DIAGNOSTICS_TOPIC, IMU_TOPIC, STATISTICS_TOPIC
from .common import (
    cdr,
    imu_cdr,
)
from .latency import LatencyAccount


def rates_qos(depth: int) -> QoSProfile:
    """The imu_array/rates subscription: BEST_EFFORT, KEEP_LAST(depth), VOLATILE.

    Why: a subscription matches a publisher only if it asks for no more than the publisher
    offers. A RELIABLE subscription would not match a best-effort driver at all (rmw reports
    incompatible QoS and no data flows), whereas a BEST_EFFORT one matches both reliable and
    best-effort publishers. Between a reliable publisher and this subscription the link is
    best effort: nothing is re-sent, so an epoch is lost only if it never reaches this
    process (on loopback or shared memory, practically never) or if this node falls more than
    `depth` epochs behind. The deep KEEP_LAST history covers the second: 1000 epochs are a
    second at 1 kHz (bench_node loses none at 1 kHz unless the machine starves the node for
    a second). A lost epoch is a gap, which the engine handles by stamp, never a wrong rate.
    Users who want a RELIABLE (or KEEP_ALL) subscription for a reliable driver can set it
    with ``qos_overrides./imu_array/rates.subscription.reliability`` in the parameter file.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


EXCLUDED = "excluded_sensors"


def excluded_value(p: Parameter) -> list[str] | str:
    """excluded_sensors' ids, or why the value is not a list of ids (str)."""
    if p.type_ == Parameter.Type.NOT_SET:
        return []
    if p.type_ == Parameter.Type.STRING_ARRAY:
        return [str(x) for x in p.value]
    if p.type_.name.endswith("_ARRAY") and len(p.value) == 0:
        return []  # [] typed as a byte or bool array by its writer
    return f"must be a list of sensor ids, got {p.value!r} ({p.type_.name.lower()})"


class ExcludedSensors:
    """The excluded_sensors parameter: declared with dynamic typing (an empty list comes
    typed as a byte or bool array from parameter files and `ros2 param set NODE
    excluded_sensors "[]"`, rclpy#912, rclcpp#1955, and must mean 'none'), a set refused
    unless it is a list of the array's ids, a set taken to `on_set`, and the value kept
    equal to the engine's exclusions; what the user gave (the file, or a set) is what a
    cleanup restores (the FDI's own exclusions are this run's)."""

    def __init__(self, node: Any, description: str, on_set: Callable[[list[str]], None],
                 sensor_ids: Callable[[], tuple[str, ...] | None]) -> None:
        """`sensor_ids`: the array's ids, or None while the node is not configured (then
        configure checks them)."""
        self._node, self._on_set, self._sensor_ids = node, on_set, sensor_ids
        d = ParameterDescriptor(name=EXCLUDED, type=ParameterType.PARAMETER_STRING_ARRAY,
                                description=description, dynamic_typing=True,
                                additional_constraints="sensor ids of sensor_ids; [] = none")
        p = node.declare_parameter(EXCLUDED, None, d)
        self._syncing = False  # the node itself is setting excluded_sensors
        if p.type_ == Parameter.Type.NOT_SET:  # shown as what it is: no id
            self._set([])
        ids = excluded_value(p)
        if isinstance(ids, str):
            raise ConfigError(f"excluded_sensors: {ids}")
        self.user = list(ids)
        #: the ids the parameter shows (None: set it again at the next `show`)
        self.shown: list[str] | None = list(ids)
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._changed)

    def value(self) -> list[str]:
        """The ids the parameter holds now."""
        ids = excluded_value(self._node.get_parameter(EXCLUDED))
        return [] if isinstance(ids, str) else ids

    def show(self, ids: list[str]) -> None:
        """The parameter shows `ids` (the engine's exclusions)."""
        if ids != self.shown:
            self.shown = list(ids)
            self._set(self.shown)

    def restore(self) -> None:
        """Back to what the user gave."""
        self._set(self.user)

    def _set(self, ids: list[str]) -> None:
        self._syncing = True
        try:
            self._node.set_parameters([Parameter(EXCLUDED, Parameter.Type.STRING_ARRAY, ids)])
        finally:
            self._syncing = False

    def _check(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse an excluded_sensors value that is not a list of the array's ids."""
        for p in params:
            if p.name != EXCLUDED:
                continue
            ids = excluded_value(p)
            if isinstance(ids, str):
                return SetParametersResult(successful=False, reason=ids)
            known = self._sensor_ids()
            unknown = sorted(set(ids) - set(known)) if known is not None else []
            if unknown:
                return SetParametersResult(successful=False, reason=(
                    f"unknown sensor id(s) {', '.join(unknown)}; the ids are "
                    f"{', '.join(known or ())}"))
        return SetParametersResult(successful=True)

    def _changed(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == EXCLUDED and not self._syncing:
                ids = excluded_value(p)
                assert not isinstance(ids, str)  # _check refused it otherwise
                self.user = list(dict.fromkeys(ids))
                self._on_set(ids)


class FaultStateTopic:
    """fdi/fault_state, latched (a program that starts later reads the state at once),
    published when anything in it changed."""

    def __init__(self, create: Callable[..., Any]) -> None:
        self._pub = create(DiagnosticArray, FAULT_STATE_TOPIC, QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._key: tuple | None = None

    @property
    def publisher(self) -> Any:
        return self._pub

    def changed(self, key: tuple) -> bool:
        """Whether `key` (what the state is made of) differs from the last one published."""
        if key == self._key:
            return False
        self._key = key
        return True

    def again(self) -> None:
        """The next state goes out whatever its key."""
        self._key = None

    def publish(self, stamp_ns: int, statuses: list[Status]) -> None:
        self._pub.publish(cdr(diagnostic_array(stamp_ns, statuses)))


@dataclass
class NodeSettings:
    """fdi_node's own parameters, as they are now (the writable ones change at run time)."""

    diagnostics_rate: float
    events_file: str
    latency_status: bool
    qos_depth: int
    statistics: str

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> NodeSettings:
        return cls(float(values["diagnostics_rate"]), str(values["events_file"]),
                   bool(values["latency_status"]), int(values["qos_depth"]),
                   str(values["statistics"]))


class Publishers:
    """FdiOutputs' sink: serializes the package's messages and publishes the bytes, and
    tells `latency` when each fdi/imu went out."""

    def __init__(self, create: Callable[..., Any], statistics: bool,
                 latency: LatencyAccount) -> None:
        """`create`: the node's create_publisher (a managed node's lifecycle publishers)."""
        self.imu = create(
            Imu, IMU_TOPIC, 100,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self.diagnostics = create(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._by_topic = {IMU_TOPIC: self.imu, DIAGNOSTICS_TOPIC: self.diagnostics}
        if statistics:
            self._by_topic[STATISTICS_TOPIC] = create(DiagnosticArray, STATISTICS_TOPIC, 100)
        self.rates_published = 0
        self.diagnostics_published = 0
        self.latency = latency

    def publishers(self) -> list[Any]:
        return list(self._by_topic.values())

    def _publisher(self, topic: str) -> Any:
        try:
            return self._by_topic[topic]
        except KeyError:
            raise KeyError(f"fdi_node has no publisher for {topic}") from None

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        self.write_raw(topic, stamp_ns, cdr(msg))

    def write_raw(self, topic: str, stamp_ns: int, data: bytes) -> None:
        self._publisher(topic).publish(bytes(data))
        if topic == IMU_TOPIC:
            self.rates_published += 1
        elif topic == DIAGNOSTICS_TOPIC:
            self.diagnostics_published += 1

    def write_imu(
        self, topic: str, stamp_ns: int, frame_id: str, rate: np.ndarray, cov: np.ndarray
    ) -> None:
        self.imu.publish(imu_cdr(stamp_ns, frame_id, rate, cov))
        self.latency.published(stamp_ns, time.time_ns())
        self.rates_published += 1


class Nowhere:
    """A sink that drops everything (for the warm-up)."""

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        cdr(msg)

    def write_raw(self, topic: str, stamp_ns: int, data: bytes) -> None:
        pass

    def write_imu(
        self, topic: str, stamp_ns: int, frame_id: str, rate: np.ndarray, cov: np.ndarray
    ) -> None:
        imu_cdr(stamp_ns, frame_id, rate, cov)


def warm_up(config: FdiConfig, node_name: str, statistics: str) -> FdiEngine:
    """Run a throwaway engine and its outputs (into nothing) over a few exact epochs, with a
    filter update and a diagnostics message among them: the first call of many numpy,
    scipy and LAPACK paths costs milliseconds (20 ms for the first compensated epoch),
    which a live node pays here instead of on its first epochs. Returns the throwaway
    engine."""
    engine = FdiEngine(config)
    outputs = FdiOutputs(config, node_name, Nowhere(), 10.0, statistics)
    H = config.geometry.H
    w = np.array([0.01, -0.02, 0.03])
    for j in range(2 * config.filtering.compensation_period + 1):
        res = engine.step_array(1 + j * 1_000_000, H @ (w * (1.0 + 0.01 * j)))
        emit_epoch(engine, outputs, res)
    return engine
