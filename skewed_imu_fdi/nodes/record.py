"""record: record live topics to a rosbag2 MCAP bag (metadata version 9), or complete one.

    record OUTPUT_BAG [--topics T ...] [--duration S] [--overwrite] [--ros-args ...]
    record --recover BAG

Subscribes in raw form (the CDR bytes, never deserialized). The package's own topics (the
default list) are subscribed at once, before any publisher is discovered, with their known
types and the QoS the package's nodes offer, so a run recorded from its start is in the bag
from its first message; should a publisher offer less (best effort, or volatile where the
package latches), the subscription is made again with what every publisher matches. Any
other topic is subscribed once it appears in the ROS graph with a publisher, with the type
the graph reports and a QoS that matches every publisher (as ``ros2 bag record`` does:
reliable only if all publishers are, transient-local only if all are). metadata.yaml holds
the publishers' offered QoS.
Stops on Ctrl-C, SIGTERM or after --duration seconds, and then takes what the subscriptions
had already received (a reliable publisher's acknowledged messages are all in the bag) and
closes the bag properly. An existing OUTPUT_BAG is left alone unless --overwrite is given.

The bag is at OUTPUT_BAG from the start and on disk every 0.5 s (durable_bag): killed
(SIGKILL, power loss), it holds what came up to the last flush and `replay` reads it as a
truncated bag (exit 3); a full disk or a file-size limit stops the recording with one line
and exit 1, keeping what was written. ``record --recover BAG`` completes such a bag (or any
MCAP bag cut short) in place, into one that rosbags, mcap and rosbag2 open.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rclpy._rclpy_pybind11 import RCLError
from rclpy.event_handler import (
    QoSSubscriptionMatchedInfo,
    SubscriptionEventCallbacks,
    UnsupportedEventTypeError,
)
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rclpy.utilities import remove_ros_args

from ..core.config import first_paragraph
from ..io.bags import TYPESTORE, BagError
from ..io.durable_bag import FLUSH_PERIOD, DurableBagWriter, recover_bag
from ..topics import (
    DIAGNOSTICS_TOPIC,
    FAULT_STATE_TOPIC,
    FAULTS_TOPIC,
    IMU_TOPIC,
    RATES_TOPIC,
    STATISTICS_TOPIC,
    TRUTH_TOPIC,
)
from .common import message_class, one_line, shut_down_meanwhile

PROG = "record"
DEFAULT_TOPICS = (RATES_TOPIC, TRUTH_TOPIC, FAULTS_TOPIC, IMU_TOPIC, DIAGNOSTICS_TOPIC,
                  STATISTICS_TOPIC, FAULT_STATE_TOPIC)
DEPTH = 1000
_JOINT_STATE, _IMU, _ARRAY = ("sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu",
                              "diagnostic_msgs/msg/DiagnosticArray")
#: the package's topics: their type, and the QoS its nodes offer on them (all reliable;
#: depth, and transient-local for the latched fault state)
CONTRACT_TOPICS: dict[str, tuple[str, QoSProfile]] = {
    "/" + topic.lstrip("/"): (msgtype, QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE))
    for topic, msgtype, depth, latched in (
        (RATES_TOPIC, _JOINT_STATE, 1000, False), (TRUTH_TOPIC, _IMU, 1000, False),
        (FAULTS_TOPIC, _ARRAY, 10, False), (IMU_TOPIC, _IMU, 100, False),
        (DIAGNOSTICS_TOPIC, _ARRAY, 10, False), (STATISTICS_TOPIC, _ARRAY, 100, False),
        (FAULT_STATE_TOPIC, _ARRAY, 1, True))
}


def absolute(topic: str) -> str:
    return "/" + topic.strip().lstrip("/")


def _time(duration: Any) -> dict[str, int]:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def offered_qos_yaml(infos: Sequence[TopicEndpointInfo | QoSProfile]) -> str:
    """The publishers' QoS as rosbag2 stores it in metadata.yaml (version 9: named enums)."""
    profiles = []
    for info in infos:
        q = info if isinstance(info, QoSProfile) else info.qos_profile
        profiles.append({
            "history": q.history.name.lower(),
            "depth": int(q.depth),
            "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(),
            "deadline": _time(q.deadline),
            "lifespan": _time(q.lifespan),
            "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": _time(q.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
        })
    return yaml.safe_dump(profiles, sort_keys=False)


def matches(qos: QoSProfile, infos: Sequence[TopicEndpointInfo]) -> bool:
    """Whether a subscription with `qos` matches every one of these publishers (it asks
    for no more reliability and durability than each offers)."""
    return all(
        (qos.reliability != ReliabilityPolicy.RELIABLE
         or i.qos_profile.reliability == ReliabilityPolicy.RELIABLE)
        and (qos.durability != DurabilityPolicy.TRANSIENT_LOCAL
             or i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)
        for i in infos)


def subscription_qos(infos: Sequence[TopicEndpointInfo]) -> QoSProfile:
    """A QoS that every one of these publishers matches, losing as little as possible."""
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _subscriber(offered: QoSProfile) -> QoSProfile:
    """The early subscription to a contract topic: what its publishers offer, deep."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                      reliability=offered.reliability, durability=offered.durability)


class Recorder(Node):
    """Raw subscriptions to the wanted topics, written to an open DurableBagWriter that is
    flushed to disk every FLUSH_PERIOD seconds. The contract's topics are subscribed at
    once (their publishers' QoS checked once discovered); others once discovered."""

    def __init__(
        self, bag: DurableBagWriter, topics: Sequence[str], duration: float | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__("record", **kwargs)
        self.bag = bag
        wanted = sorted({absolute(t) for t in topics})
        self.pending = {t for t in wanted if t not in CONTRACT_TOPICS}
        self.counts: dict[str, int] = {}
        self._recording: dict[str, Subscription] = {}
        self._types: dict[str, str] = {}
        self._in_bag: set[str] = set()
        #: subscribed before discovery: their publishers' QoS is still to be checked
        self._unchecked = {t for t in wanted if t in CONTRACT_TOPICS}
        for topic in sorted(self._unchecked):
            msgtype, qos = CONTRACT_TOPICS[topic]
            self._subscribe(topic, msgtype, _subscriber(qos))
        self.deadline = None if duration is None else time.monotonic() + duration
        self._discovery = self.create_timer(0.05, self._discover)
        self._flush = self.create_timer(FLUSH_PERIOD, bag.flush)
        self._discover()

    @property
    def done(self) -> bool:
        return self.deadline is not None and time.monotonic() >= self.deadline

    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile) -> None:
        old = self._recording.pop(topic, None)
        if old is not None:
            self.destroy_subscription(old)
        self._types[topic] = msgtype
        self.counts.setdefault(topic, 0)
        make = partial(self.create_subscription, message_class(msgtype), topic,
                       partial(self._on_message, topic), qos, raw=True)
        try:  # each match said (a harness waits for it before the run it records starts)
            self._recording[topic] = make(event_callbacks=SubscriptionEventCallbacks(
                matched=partial(self._on_matched, topic), use_default_callbacks=False))
        except UnsupportedEventTypeError:
            self._recording[topic] = make()
        self.get_logger().info(
            f"recording {topic} ({msgtype}, {qos.reliability.name.lower()}, "
            f"{qos.durability.name.lower()})"
        )

    def _discover(self) -> None:
        """Subscribe to the wanted topics that now have a publisher; check the early
        subscriptions against their publishers' QoS once these are known."""
        if not self.pending and not self._unchecked:
            return
        types = dict(self.get_topic_names_and_types())
        for topic in sorted(self._unchecked):
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            self._unchecked.discard(topic)
            offered = sorted({i.topic_type for i in infos})  # the publishers' types
            if self._types[topic] not in offered:
                # not the package's message on its name: record what is published there
                if topic in self._in_bag or offered[0] not in TYPESTORE.types:
                    self.get_logger().error(
                        f"{topic} carries {offered[0]}, not {self._types[topic]}: not recorded")
                    self.destroy_subscription(self._recording.pop(topic))
                    continue
                self.get_logger().warning(
                    f"{topic} carries {offered[0]}, not {self._types[topic]}: recording that")
                self._subscribe(topic, offered[0], subscription_qos(infos))
            elif not matches(self._recording[topic].qos_profile, infos):
                self.get_logger().warning(
                    f"{topic}: a publisher offers less than {PROG} asked for; subscribing "
                    "again with what every publisher matches")
                self._subscribe(topic, self._types[topic], subscription_qos(infos))
        for topic in sorted(self.pending):
            if topic not in types:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: the offered QoS is not known yet
            self.pending.discard(topic)
            msgtype = types[topic][0]
            if len(types[topic]) > 1:
                self.get_logger().warning(f"{topic} has several types; recording {msgtype}")
            if msgtype not in TYPESTORE.types:
                self.get_logger().error(f"{topic}: type {msgtype} unknown, not recorded")
                continue
            self._subscribe(topic, msgtype, subscription_qos(infos))
            self._add_to_bag(topic, infos)
        if not self.pending and not self._unchecked:
            self._discovery.cancel()
            self.get_logger().info("all topics subscribed")

    def _on_matched(self, topic: str, info: QoSSubscriptionMatchedInfo) -> None:
        if info.current_count_change > 0:
            self.get_logger().info(f"{topic}: matched {info.current_count} publisher(s)")

    def _add_to_bag(self, topic: str, infos: Sequence[TopicEndpointInfo]) -> None:
        """The topic's connection, with its publishers' offered QoS (for a contract topic
        whose first message came before its publisher was in the graph: the QoS the
        package's nodes offer)."""
        offered = list(infos) or [CONTRACT_TOPICS[topic][1]]
        self.bag.add_topic(topic, self._types[topic], offered_qos_yaml(offered))
        self._in_bag.add(topic)

    def _on_message(self, topic: str, data: bytes) -> None:
        if topic not in self._in_bag:
            self._add_to_bag(topic, self.get_publishers_info_by_topic(topic))
        self.bag.write_raw(topic, self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def drain(self) -> None:
        """Take what the subscriptions hold after a stop: the reader queues keep messages
        that DDS has received (and acknowledged to a reliable publisher) but no callback has
        taken yet. Taken straight from each queue until it is empty, and at most its depth:
        no more can have been waiting at the stop (a fast publisher adds only what comes
        while its queue empties)."""
        for topic, sub in self._recording.items():
            with sub.handle:
                for _ in range(sub.qos_profile.depth):
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    self._on_message(topic, taken[0])


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv if argv is None else [PROG, *argv])
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("output", type=Path,
                    help="bag folder to create (with --recover: the bag to complete)")
    ap.add_argument("--topics", nargs="+", default=list(DEFAULT_TOPICS),
                    help=f"topics to record (default: {' '.join(DEFAULT_TOPICS)})")
    ap.add_argument("--duration", type=float, help="stop after this many seconds")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an existing bag (it is removed when recording starts)")
    ap.add_argument("--recover", action="store_true",
                    help="complete the bag OUTPUT_BAG that a killed or failed recording left "
                    "(every complete message kept), then exit")
    args = ap.parse_args(remove_ros_args(args_in)[1:])
    if args.recover:
        try:
            print(f"{PROG}: {recover_bag(args.output).text()}", file=sys.stderr)
        except BagError as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return 1
        return 0
    if args.duration is not None and not args.duration > 0:
        ap.error("--duration must be > 0")
    # Over a file-size limit (ulimit -f), a write fails with EFBIG instead of killing us.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        writer = DurableBagWriter(args.output, overwrite=args.overwrite)
    except BagError as exc:
        hint = " (use --overwrite to replace it)" if "exists" in str(exc) else ""
        print(f"{PROG}: error: {exc}{hint}", file=sys.stderr)
        return 2
    # Our handlers, not rclpy's: rclpy's would shut the context down at once, and what the
    # subscriptions had received but not yet handed over would be lost.
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    try:
        rclpy.init(args=args_in, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    counts: dict[str, int] = {}
    try:
        with writer as bag:
            node: Recorder | None = None
            try:
                executor = SingleThreadedExecutor()
                node = Recorder(bag, args.topics, args.duration)
                executor.add_node(node)
                while rclpy.ok() and not node.done and not stop:
                    executor.spin_once(timeout_sec=0.1)
                if rclpy.ok():
                    node.drain()
            except BaseException as exc:
                if not shut_down_meanwhile(exc):
                    raise  # the bag is still closed properly, with what came before
            finally:
                if node is not None:
                    counts = dict(node.counts)
                    node.destroy_node()
    except BagError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown()
    total = sum(counts.values())
    detail = ", ".join(f"{t} {n}" for t, n in sorted(counts.items())) or "no topic appeared"
    print(f"{PROG}: wrote {total} messages to {writer.path} ({detail})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
