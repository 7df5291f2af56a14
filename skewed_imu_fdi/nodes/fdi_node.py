"""fdi_node: compensation filtering, detection, isolation and reconfiguration, live.

    ros2 run skewed_imu_fdi fdi_node --ros-args --params-file PARAMS.yaml

Subscribes to ``imu_array/rates`` (sensor_msgs/JointState), runs every epoch through the
same :class:`FdiEngine` as ``replay`` and publishes ``fdi/imu`` (sensor_msgs/Imu, the
reconfigured rate), ``/diagnostics`` and ``fdi/statistics`` (the tests' statistics; parameter
``statistics``) through the same :class:`FdiOutputs`, so a bag streamed to this node and the
same bag replayed give the same events and messages (``/diagnostics`` aside, which the node
stamps from its clock, as diagnostic_updater does, and names with its fully qualified name
in a namespace).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy.logging
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import (
    SubscriptionEventCallbacks,
    UnsupportedEventTypeError,
)
from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState

from ..core.config import FDI_PARAMETERS, SHARED_PARAMETERS, ConfigError
from ..core.engine import FdiConfig, FdiEngine
from ..core.engine_report import isolation_price
from ..core.inputs import NameMapper
from ..core.status import OK, Status
from ..io.bags import diagnostic_array
from ..io.jsonio import check_writable, write_json
from ..outputs.fault_state import fault_state_statuses
from ..outputs.fdi_outputs import FdiOutputs, emit_epoch
from ..topics import DIAGNOSTICS_TOPIC
from .common import (
    EXIT_WRITE,
    hardware_prefix,
    one_line,
    run_node,
    status_prefix,
    usage,
    wants_help,
)
from .fdi_input import InputWatch, RatesDecoder
from .fdi_io import (
    EXCLUDED,
    ExcludedSensors,
    FaultStateTopic,
    NodeSettings,
    Publishers,
    rates_qos,
    warm_up,
)
from .fdi_log import EpochLog
from .latency import LatencyAccount, latency_report
from .params import declare, is_placeholder, unknown_overrides
from .specs import (
    FDI_NODE_PARAMETERS,
    read_elsewhere,
)

NODE_NAME = "fdi_node"
LATENCY_PERIOD = 1.0  # s of wall time between latency statuses
DRAIN_MAX = 100  # queued epochs taken per callback beyond its own (timers run in between)
#: the fault state's reason while a lifecycle node is inactive
INACTIVE = "inactive: the node takes no input until it is activated"


class FdiNodeBase:
    """What fdi_node and its managed (lifecycle) twin share: the parameters, the engine and
    its outputs, the input, the fault state and the timers. The plain node goes through the
    phases at construction (`FdiNode`), the managed one on its transitions
    (`FdiLifecycleNode`): `_declare_parameters`, `_configure` (validates them, builds the
    engine and the publishers), `_activate` (the subscription and the timers),
    `_deactivate`, `_cleanup`."""

    engine: FdiEngine | None

    @property
    def status_prefix(self) -> str:
        """`common.status_prefix` of this node."""
        return status_prefix(self)  # type: ignore[arg-type]

    @property
    def hardware_prefix(self) -> str:
        """`common.hardware_prefix` of this node."""
        return hardware_prefix(self)  # type: ignore[arg-type]

    @property
    def received(self) -> int:
        """The input messages received."""
        return self.watch.received

    def _create_publisher(self, *args: Any, **kwargs: Any) -> Any:
        """The outputs' publishers: plain ones (a managed node's are lifecycle publishers,
        which publish only while it is active)."""
        return self.create_publisher(*args, **kwargs)  # type: ignore[attr-defined]

    def _destroy_publisher(self, pub: Any) -> None:
        self.destroy_publisher(pub)  # type: ignore[attr-defined]

    def _declare_parameters(self, *, managed: bool = False) -> None:
        """Declare every parameter (run-time changes of the writable ones are taken; a
        `managed` node's read-only ones may change until it is configured)."""
        own = tuple(s for s in FDI_NODE_PARAMETERS if s.name != EXCLUDED)
        self._specs = SHARED_PARAMETERS + FDI_PARAMETERS + own
        self.engine = None
        declare(self, self._specs, self._on_change,
                configured=(lambda: self.engine is not None) if managed else None,
                fixed=("executor",),  # the executor is built once, at start
                checks={"events_file": _events_file_ok})
        spec = next(s for s in FDI_NODE_PARAMETERS if s.name == EXCLUDED)
        self.excluded = ExcludedSensors(
            self, spec.description, self._set_excluded,
            lambda: self.config.sensor_ids if self.engine is not None else None)
        self._subscription = self._timer = self._take = None
        self._active = False

    def _parameter_values(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """The parameters as they are now: the FDI's (those set) and the node's own."""
        values: dict[str, Any] = {}
        for spec in self._specs:
            try:
                p = self.get_parameter(spec.name)
            except ParameterUninitializedException:
                continue  # declared by type only and not given: the spec's default applies
            if p.type_ != Parameter.Type.NOT_SET and not is_placeholder(spec, p.value):
                values[spec.name] = p.value if isinstance(p.value, str | bool | int | float) \
                    else list(p.value)
        own = tuple(s for s in FDI_NODE_PARAMETERS if s.name != EXCLUDED)
        node_values = {s.name: values.pop(s.name, s.default) for s in own}
        return values, node_values

    def _configure(self) -> None:
        """Validate the parameters and build the engine, its outputs and the publishers
        (ConfigError with a one-line reason for a bad parameter)."""
        values, node_values = self._parameter_values()
        self.config = FdiConfig.from_parameters(values)
        log = self.get_logger()
        for w in self.config.warnings:
            log.warning(w)
        #: parameters given that no executable of the package takes (a typo), ignored
        self.ignored_parameters = unknown_overrides(self, read_elsewhere("fdi_node"))
        for name in self.ignored_parameters:
            log.warning(f"unknown parameter '{name}' ignored")

        self.engine = engine = FdiEngine(self.config)
        self.mapper = NameMapper(self.config.sensor_ids)
        by_hand = self.excluded.value()
        unknown = sorted(set(by_hand) - set(self.config.sensor_ids))
        if unknown:
            raise ConfigError(f"excluded_sensors: unknown sensor id(s) {', '.join(unknown)}")
        engine.exclude_by_hand(by_hand)
        self.excluded.shown = list(engine.excluded_ids)
        self.settings = settings = NodeSettings.from_values(node_values)
        self.executor_kind = str(node_values["executor"])  # read by run_node
        # stamps compare with the system clock unless the node runs on /clock
        sim_time = self.has_parameter("use_sim_time") and bool(
            self.get_parameter("use_sim_time").value)
        self.sink = Publishers(self._create_publisher, settings.statistics != "off",
                               LatencyAccount(wall_stamps=not sim_time))
        self.fault_state = FaultStateTopic(self._create_publisher)
        self._last_latency = time.monotonic()
        self.outputs = FdiOutputs(
            self.config, self.status_prefix, self.sink, settings.diagnostics_rate,
            settings.statistics, hardware_prefix=self.hardware_prefix,
            clock=lambda: self.get_clock().now().nanoseconds)
        warm_up(self.config, self.status_prefix, settings.statistics)
        self.decode = RatesDecoder(self.config.inputs.input_frame_id or self.config.frame_id)
        self.epoch_log = EpochLog(log, engine)
        self.watch = InputWatch(engine.n, self.config.inputs.rates_topic,
                                float(node_values["stale_timeout"]), time.monotonic())
        self._last_diag = -np.inf

    def _start_timer(self) -> None:
        self._timer = self.create_timer(max(0.005, 0.25 / self.settings.diagnostics_rate),
                                        self._on_tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _activate(self) -> None:
        """Start taking the input: the subscription, the wall-clock timer, the fault state."""
        self.watch.start(time.monotonic())  # stale counts from the activation
        self.engine.resume_input()  # (after a deactivation the stream jumps ahead)
        self._active = True
        self._start_timer()

        def subscribe(events: SubscriptionEventCallbacks) -> Any:
            return self.create_subscription(
                JointState, self.config.inputs.rates_topic, self._on_rates,
                rates_qos(self.settings.qos_depth),
                qos_overriding_options=QoSOverridingOptions.with_default_policies(),
                event_callbacks=events,
                raw=True,  # decoded by bagio's JointStateDecoder, as replay decodes bags
            )

        # best effort, volatile: no publisher can be incompatible, so the one QoS event
        # taken is the middleware's count of messages it lost (where it reports them)
        try:
            self._subscription = subscribe(SubscriptionEventCallbacks(
                message_lost=self._on_message_lost, use_default_callbacks=False))
        except UnsupportedEventTypeError:
            self._subscription = subscribe(SubscriptionEventCallbacks(
                use_default_callbacks=False))
        # rclpy's own way to take a message (Executor._take_subscription), for draining the
        # queue under the SingleThreadedExecutor; the EventsExecutor takes every message
        # itself (and cheaply), so the node leaves its queue alone
        self._take = (None if self.executor_kind == "events"
                      else getattr(self._subscription.handle, "take_message", None))
        self.fault_state.again()
        # until the first message every sensor is stale: nothing says healthy before data
        self._publish_fault_state(frozenset(range(self.engine.n)), self.watch.no_input_yet())
        cfg = self.config
        qos = self._subscription.qos_profile
        self.get_logger().info(
            f"{len(cfg.sensor_ids)} sensors ({', '.join(cfg.sensor_ids)}), detector "
            f"{cfg.detection.detector}, window {cfg.detection.window}, compensation "
            f"{'on' if cfg.compensation_enabled else 'off'}, mode {self.engine.mode}; "
            f"listening on {self._subscription.topic_name} ({qos.reliability.name.lower()}, "
            f"{qos.history.name.lower()} {qos.depth}; executor {self.executor_kind})"
        )
        price = isolation_price(self.engine)
        if price:
            self.get_logger().info(price)

    def _deactivate(self) -> None:
        """Stop taking the input (the engine keeps its state); the latched fault state then
        says that nothing is taken (every sensor stale)."""
        if self._active and self.engine is not None:
            self._active = False
            self.fault_state.again()
            self._publish_fault_state(frozenset(range(self.engine.n)), INACTIVE)
        if self._subscription is not None:
            self.destroy_subscription(self._subscription)
            self._subscription = None
            self._take = None
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None

    def _cleanup(self) -> None:
        """Drop the engine and the publishers (a later configure starts afresh)."""
        self._deactivate()
        for pub in (*self.sink.publishers(), self.fault_state.publisher):
            self._destroy_publisher(pub)
        self.engine = None
        self.excluded.restore()  # the next configure starts from what the user gave

    # ------------------------------------------------------------------------------ input
    def _on_rates(self, data: bytes) -> None:
        """One epoch, then those already waiting (at most DRAIN_MAX more).

        The executor's cost per wake-up (rebuilding its wait set) is several times the
        engine's per epoch; when the node has fallen behind, taking the queued epochs here
        catches up at the engine's speed instead of the executor's.
        """
        self._epoch(data)
        take = self._take
        if take is None:
            return
        for _ in range(DRAIN_MAX):
            try:
                with self._subscription.handle:
                    taken = take(JointState, True)
            except Exception:  # rclpy's internals changed, or shutting down: stop draining
                return
            if taken is None:
                return
            self._epoch(taken[0])

    def _on_message_lost(self, info: Any) -> None:
        """The middleware's count of messages it lost before they reached the node."""
        self.watch.middleware_lost = int(info.total_count)

    def _epoch(self, data: bytes) -> None:
        taken_ns = time.time_ns()
        (stamp_ns, names, velocities), warnings = self.decode(data)
        for text in warnings:
            self.get_logger().warning(text)
        latency = self.sink.latency
        far = latency.taken(stamp_ns, taken_ns)
        if far is not None and latency.far:
            self.get_logger().info(
                f"input stamped {far:+.6g} s from this node's clock (a bag republished with "
                "its old stamps, or another machine's clock): latency is timed from the "
                "taking of each message only, the node's own processing")
        elif far is not None:
            self.get_logger().info(
                f"input stamped near this node's clock again ({far * 1e3:+.3g} ms): latency "
                "is timed from the stamps again")
        now = time.monotonic()
        m, problem, kind = self.mapper.to_array(names, velocities)
        self.watch.message(now, m)
        if m is None:
            res = self.engine.reject(stamp_ns, problem, kind)
        else:
            res = self.engine.step_array(stamp_ns, m, defer=True)
        self.watch.result(res.accepted, res.reason, now)
        stale = self.watch.stale(now)
        if emit_epoch(self.engine, self.outputs, res, stale=stale):
            self._last_diag = now
        self.epoch_log.report(res)
        self._publish_fault_state(stale, "" if res.accepted else res.reason)

    # ------------------------------------------------------------------ the fault state
    def _publish_fault_state(self, stale: frozenset[int], problem: str = "") -> None:
        """fdi/fault_state when anything in it changed (states, stale sensors, the mode,
        the last event, a refused input); and excluded_sensors kept equal to the engine's
        exclusions."""
        engine = self.engine
        # per epoch: the key holds what is at hand (indices, no id lists built)
        key = (engine.states, stale, engine.mode, len(engine.events), engine.detected,
               tuple(engine.excluded), engine.calibrating, problem)
        if not self.fault_state.changed(key):
            return
        self.excluded.show(list(engine.excluded_ids))
        statuses = fault_state_statuses(engine.status(), self.config, stale,
                                        self.hardware_prefix, problem)
        self.fault_state.publish(self._diagnostics_stamp(), statuses)

    def _set_excluded(self, wanted: list[str]) -> None:
        """excluded_sensors set from outside: exclude the new ids by hand, readmit the ids
        taken out."""
        engine = self.engine
        if engine is None:  # managed, not configured: configure reads the parameter
            return
        now = set(engine.excluded_ids)
        out = engine.exclude_by_hand([s for s in wanted if s not in now])
        back = engine.readmit([s for s in now if s not in wanted])
        log = self.get_logger()
        if out:
            log.warning(f"excluded by hand: {', '.join(out)}; mode {engine.mode}")
        if back:
            self.watch.readmitted([self.config.sensor_ids.index(s) for s in back],
                                  time.monotonic())
            how = " (compensation states restarted, learnt again after a probation)" \
                if engine.filter is not None else ""
            log.warning(f"readmitted: {', '.join(back)}{how}; mode {engine.mode}")
        self.epoch_log.mode = engine.mode
        now_s = time.monotonic()
        stale = self.watch.stale(now_s) if self._active else frozenset(range(engine.n))
        if self._active:
            self.outputs.diagnostics(self._diagnostics_stamp(), engine.status(), stale=stale)
        # the parameter shows the set as the engine holds it (sorted, once each)
        self.excluded.shown = None
        self.fault_state.again()
        self._publish_fault_state(stale)

    # ----------------------------------------------------------------------------- timers
    def _on_tick(self) -> None:
        """Diagnostics from wall time when the input is silent (so STALE shows), at most
        `diagnostics_rate` a second; the latency status every LATENCY_PERIOD."""
        now = time.monotonic()
        if self.settings.latency_status and now - self._last_latency >= LATENCY_PERIOD:
            self._publish_latency(now - self._last_latency)
            self._last_latency = now
        if now - self._last_diag < 1.2 / self.settings.diagnostics_rate:
            return
        problem = self.watch.problem(now)
        stale = self.watch.stale_or_all(now)
        self.outputs.diagnostics(
            self._diagnostics_stamp(), self.engine.status(), stale=stale,
            input_problem=problem,
        )
        self._publish_fault_state(stale, problem)
        self._last_diag = now

    def _diagnostics_stamp(self) -> int:
        """The node's clock, as diagnostic_updater stamps; under use_sim_time before the
        first /clock (which reads 0) the last input's stamp, else the system clock."""
        return (self.get_clock().now().nanoseconds or self.engine.gate.last_stamp_ns
                or time.time_ns())

    def _publish_latency(self, period: float) -> None:
        """One DiagnosticArray on /diagnostics with the status 'NODE: latency' (latency.py's
        `latency_report`; a separate message, so the stamp-scheduled diagnostics stay those
        that replay writes)."""
        latency = self.sink.latency
        message, values = latency_report(latency.roll(), latency.total, period)
        now_ns = self._diagnostics_stamp()
        self.sink.write(DIAGNOSTICS_TOPIC, now_ns, diagnostic_array(
            now_ns, [Status(OK, f"{self.status_prefix}: latency", message,
                            self.hardware_prefix + self.config.frame_id, values)]))

    def _on_change(self, name: str, value: Any) -> None:
        """Run-time changes of the writable parameters (validated before this is called;
        a managed node not configured yet reads them at configure)."""
        if self.engine is not None:
            settings = self.settings
            if name == "diagnostics_rate":
                settings.diagnostics_rate = float(value)
                self.outputs.set_diagnostics_rate(settings.diagnostics_rate)
                if self._timer is not None:
                    self.destroy_timer(self._timer)
                    self._start_timer()
            elif name == "stale_timeout":
                self.watch.stale_timeout = float(value)
            elif name == "events_file":
                settings.events_file = str(value)
            elif name == "latency_status":
                settings.latency_status = bool(value)
                self._last_latency = time.monotonic()
        self.get_logger().info(f"parameter {name} set to {value!r}")

    # --------------------------------------------------------------------------- shutdown
    def summary(self) -> dict[str, Any]:
        """The events JSON (replay --events' format) plus the messages received, the rates
        published and the latency totals."""
        lost = self.watch.middleware_lost
        return {**self.engine.summary(), "received": self.watch.received,
                **({"middleware_lost": lost} if lost else {}),
                "published_rates": self.sink.rates_published,
                "latency": self.sink.latency.summary()}

    def finish(self) -> int:
        """Log the latency since the start; write the events file, if one is set (called
        once, at shutdown); the exit status: EXIT_WRITE when the events were lost."""
        latency = self.sink.latency
        latency.roll()
        if self.sink.rates_published:
            # not the node's logger: the context is shut down by now, and that one would
            # also try /rosout
            rclpy.logging.get_logger(f"{self.get_name()}.latency").info(
                f"{self.sink.rates_published} fdi/imu published; latency from the stamp: "
                f"{latency.total['stamp_to_publish'].text()}; from taking the input: "
                f"{latency.total['take_to_publish'].text()}")
        if not self.settings.events_file:
            return 0
        path = Path(self.settings.events_file)
        try:
            write_json(path, self.summary())
        except OSError as exc:
            print(f"{self.get_name()}: error: cannot write {path}: {exc.strerror}; the "
                  "events are lost", file=sys.stderr)
            return EXIT_WRITE
        return 0


class FdiNode(FdiNodeBase, Node):
    """The FDI engine behind a JointState subscription, an Imu and a diagnostics publisher,
    running from its construction."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._declare_parameters()
        self._configure()  # ConfigError: caught by main
        self._activate()


class FdiLifecycleNode(FdiNodeBase, LifecycleNode):
    """fdi_node as a managed node (REP 2002's lifecycle, as navigation stacks drive it):
    constructed with its parameters declared; configure validates them and builds the
    engine and its lifecycle publishers (a bad parameter: the transition fails with the
    reason in the log, the node stays unconfigured); activate starts the publishers, the
    subscription and the timers (nothing is published while inactive, a change of
    excluded_sensors then included: the fault state goes out on activation); deactivate
    stops taking input, keeping the engine's state; cleanup drops the engine. The events
    file is written at exit, if an engine is configured then."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._declare_parameters(managed=True)
        self.executor_kind = str(self.get_parameter("executor").value)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configure()
        except ConfigError as exc:
            self.get_logger().error(f"configure: {one_line(exc)}")
            self.engine = None
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def _create_publisher(self, *args: Any, **kwargs: Any) -> Any:
        return self.create_lifecycle_publisher(*args, **kwargs)

    def _destroy_publisher(self, pub: Any) -> None:
        self.destroy_lifecycle_publisher(pub)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # the publishers first: the fault state goes out
        self._activate()
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._cleanup()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        return TransitionCallbackReturn.SUCCESS

    def finish(self) -> int:
        return super().finish() if self.engine is not None else 0


def _events_file_ok(value: str) -> None:
    """events_file must be writable where it is set, not found out at exit ('' = none)."""
    if value:
        check_writable(Path(value), "events_file")


def main(args: list[str] | None = None) -> int:
    if wants_help(args):
        print(usage(__doc__, [("shared parameters (the contract's)", SHARED_PARAMETERS),
                              ("the FDI's parameters", FDI_PARAMETERS),
                              ("fdi_node's own", FDI_NODE_PARAMETERS)]))
        return 0
    return run_node(NODE_NAME, FdiNode, args)


def lifecycle_main(args: list[str] | None = None) -> int:
    """fdi_lifecycle_node: the same FDI as a managed node, waiting for configure."""
    if wants_help(args):
        print(usage(FdiLifecycleNode.__doc__ or "", [
            ("shared parameters (the contract's)", SHARED_PARAMETERS),
            ("the FDI's parameters", FDI_PARAMETERS), ("fdi_node's own", FDI_NODE_PARAMETERS)]))
        return 0
    return run_node("fdi_lifecycle_node", FdiLifecycleNode, args)


if __name__ == "__main__":
    sys.exit(main())
