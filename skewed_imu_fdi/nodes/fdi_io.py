"""fdi_node's input and outputs: the QoS of its input, the publishers its outputs write
through (CDR bytes, with the latency of each fdi/imu), the excluded_sensors value, and the
warm-up that pays the first calls of numpy's paths before the first epoch."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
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

from ..core.engine import FdiConfig, FdiEngine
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
    for j in range(2 * config.compensation_period + 1):
        res = engine.step_array(1 + j * 1_000_000, H @ (w * (1.0 + 0.01 * j)))
        emit_epoch(engine, outputs, res)
    return engine
