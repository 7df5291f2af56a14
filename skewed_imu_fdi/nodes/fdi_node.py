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
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import (
    SubscriptionEventCallbacks,
    UnsupportedEventTypeError,
)
from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ..core.config import FDI_PARAMETERS, SHARED_PARAMETERS, ConfigError
from ..core.engine import FdiConfig, FdiEngine
from ..core.engine_report import isolation_price, restart_text
from ..core.input_gate import FrameCheck
from ..core.inputs import NameMapper
from ..core.reconfiguration import mode_text
from ..core.results import StepResult
from ..core.status import OK, Status
from ..io.bags import JointStateDecoder, diagnostic_array
from ..io.jsonio import check_writable, write_json
from ..outputs.fault_state import FAULT_STATE_TOPIC, fault_state_statuses
from ..outputs.fdi_outputs import FdiOutputs, emit_epoch
from ..outputs.reporting import event_text
from ..topics import DIAGNOSTICS_TOPIC
from .common import (
    EXIT_WRITE,
    cdr,
    hardware_prefix,
    one_line,
    run_node,
    status_prefix,
    usage,
    wants_help,
)
from .fdi_io import EXCLUDED, Publishers, excluded_value, rates_qos, warm_up
from .latency import LatencyAccount
from .params import declare, is_placeholder, unknown_overrides
from .specs import (
    FDI_NODE_PARAMETERS,
    read_elsewhere,
)

NODE_NAME = "fdi_node"
_NONE: frozenset[int] = frozenset()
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
        self._declare_excluded()
        self._syncing = False  # the node itself is setting excluded_sensors
        self.add_on_set_parameters_callback(self._check_excluded)
        self.add_post_set_parameters_callback(self._excluded_changed)
        self.engine = None
        self._subscription = self._timer = self._take = None
        self._active = False
        #: excluded_sensors as the user gave it (the file, or a set): what a cleanup
        #: restores (the FDI's own exclusions are this run's)
        self._user_excluded = list(self._given_excluded)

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
        ids = excluded_value(self.get_parameter(EXCLUDED))
        node_values[EXCLUDED] = [] if isinstance(ids, str) else ids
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

        self.engine = FdiEngine(self.config)
        self.mapper = NameMapper(self.config.sensor_ids)
        by_hand = node_values[EXCLUDED]
        unknown = sorted(set(by_hand) - set(self.config.sensor_ids))
        if unknown:
            raise ConfigError(f"excluded_sensors: unknown sensor id(s) {', '.join(unknown)}")
        self.engine.exclude_by_hand(by_hand)
        self._shown_excluded = list(self.engine.excluded_ids)
        self.diagnostics_rate = float(node_values["diagnostics_rate"])
        self.stale_timeout = float(node_values["stale_timeout"])
        self.events_file = str(node_values["events_file"])
        self.executor_kind = str(node_values["executor"])  # read by run_node
        self.latency_status = bool(node_values["latency_status"])
        self._qos_depth = int(node_values["qos_depth"])
        statistics = str(node_values["statistics"])
        # stamps compare with the system clock unless the node runs on /clock
        sim_time = self.has_parameter("use_sim_time") and bool(
            self.get_parameter("use_sim_time").value)
        self.latency = LatencyAccount(wall_stamps=not sim_time)
        self.sink = Publishers(self._create_publisher, statistics != "off", self.latency)
        # latched: a program that starts later reads the state at once
        self._fault_state_pub = self._create_publisher(
            DiagnosticArray, FAULT_STATE_TOPIC, QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._fault_state_key: tuple | None = None
        self._last_latency = time.monotonic()
        self.outputs = FdiOutputs(
            self.config, self.status_prefix, self.sink, self.diagnostics_rate, statistics,
            hardware_prefix=self.hardware_prefix,
            clock=lambda: self.get_clock().now().nanoseconds)
        warm_up(self.config, self.status_prefix, statistics)
        self.received = 0
        self.middleware_lost = 0
        self._decoder = JointStateDecoder()
        self._frames = FrameCheck(self.config.input_frame_id or self.config.frame_id)
        self._kinds_logged: set[str] = set()
        self._noise_warned = False
        self._mode = self.engine.mode
        now = time.monotonic()
        self._started = now
        self._last_msg: float | None = None
        self._last_accepted = now
        self._refusal = ""  # the last refused epoch's reason
        self._restarts_logged = 0
        self._last_seen = np.full(self.engine.n, now)  # a sensor never seen is stale too
        self._last_diag = -np.inf
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

    def _activate(self) -> None:
        """Start taking the input: the subscription, the wall-clock timer, the fault state."""
        now = time.monotonic()
        self._started = now
        self._last_msg = None
        self._last_seen[:] = now  # stale counts from the activation
        self.engine.resume_input()  # (after a deactivation the stream jumps ahead)
        self._active = True
        self._timer = self.create_timer(self._tick_period(), self._on_tick, clock=self._steady)
        def subscribe(events: SubscriptionEventCallbacks) -> Any:
            return self.create_subscription(
                JointState, self.config.rates_topic, self._on_rates, rates_qos(self._qos_depth),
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
        self._fault_state_key = None
        # until the first message every sensor is stale: nothing says healthy before data
        self._publish_fault_state(frozenset(range(self.engine.n)), self._no_input_yet())
        cfg = self.config
        qos = self._subscription.qos_profile
        self.get_logger().info(
            f"{len(cfg.sensor_ids)} sensors ({', '.join(cfg.sensor_ids)}), detector "
            f"{cfg.detector}, window {cfg.window}, compensation "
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
            self._fault_state_key = None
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
        for pub in (*self.sink.publishers(), self._fault_state_pub):
            self._destroy_publisher(pub)
        self.engine = None
        self._syncing = True  # the next configure starts from what the user gave
        try:
            self.set_parameters([Parameter(EXCLUDED, Parameter.Type.STRING_ARRAY,
                                           self._user_excluded)])
        finally:
            self._syncing = False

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

    def _decode(self, data: bytes) -> tuple[int, Any, Any]:
        """(stamp ns, names, velocities) of a JointState's CDR bytes: bagio's decoder (the
        one replay reads bags with), else rclpy's for whatever it does not handle; a WARN
        for a frame other than the one expected, and for position/effort values."""
        fast = self._decoder(data)
        if fast is not None:
            frame, extra = fast[1], self._decoder.extra
            out = fast[0], fast[2], fast[3]
        else:
            msg = deserialize_message(data, JointState)
            stamp = msg.header.stamp
            frame, extra = msg.header.frame_id, (len(msg.position), len(msg.effort))
            out = stamp.sec * 1_000_000_000 + stamp.nanosec, msg.name, msg.velocity
        if frame != self._frames.expected or extra != (0, 0):
            for text in (self._frames.frame(frame), self._frames.extra(*extra)):
                if text:
                    self.get_logger().warning(text)
        return out

    def _on_message_lost(self, info: Any) -> None:
        """The middleware's count of messages it lost before they reached the node."""
        self.middleware_lost = int(info.total_count)

    def _epoch(self, data: bytes) -> None:
        taken_ns = time.time_ns()
        stamp_ns, names, velocities = self._decode(data)
        far = self.latency.taken(stamp_ns, taken_ns)
        if far is not None and self.latency.far:
            self.get_logger().info(
                f"input stamped {far:+.6g} s from this node's clock (a bag republished with "
                "its old stamps, or another machine's clock): latency is timed from the "
                "taking of each message only, the node's own processing")
        elif far is not None:
            self.get_logger().info(
                f"input stamped near this node's clock again ({far * 1e3:+.3g} ms): latency "
                "is timed from the stamps again")
        now = time.monotonic()
        self.received += 1
        self._last_msg = now
        m, problem, kind = self.mapper.to_array(names, velocities)
        if m is None:
            res = self.engine.reject(stamp_ns, problem, kind)
        else:
            self._last_seen[np.isfinite(m)] = now
            # the filter update waits until fdi/imu is out (emit_epoch completes it)
            res = self.engine.step_array(stamp_ns, m, defer=True)
        if res.accepted:
            self._last_accepted = now
        else:
            self._refusal = res.reason
        stale = self._stale(now)
        if emit_epoch(self.engine, self.outputs, res, stale=stale):
            self._last_diag = now
        self._report(res)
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
        if key == self._fault_state_key:
            return
        self._fault_state_key = key
        if engine.excluded_ids != self._shown_excluded:
            self._shown_excluded = list(engine.excluded_ids)
            self._syncing = True
            try:
                self.set_parameters([Parameter("excluded_sensors", Parameter.Type.STRING_ARRAY,
                                               self._shown_excluded)])
            finally:
                self._syncing = False
        statuses = fault_state_statuses(engine.status(), self.config, stale,
                                        self.hardware_prefix, problem)
        self._fault_state_pub.publish(cdr(diagnostic_array(self._diagnostics_stamp(),
                                                           statuses)))

    def _declare_excluded(self) -> list[str]:
        """Declare excluded_sensors (string[]) with dynamic typing: an empty list comes typed
        as a byte or bool array from parameter files and `ros2 param set NODE
        excluded_sensors "[]"` (rclpy#912, rclcpp#1955), and must mean 'none'. Returns its
        value at start-up."""
        spec = next(s for s in FDI_NODE_PARAMETERS if s.name == EXCLUDED)
        d = ParameterDescriptor(name=EXCLUDED, type=ParameterType.PARAMETER_STRING_ARRAY,
                                description=spec.description, dynamic_typing=True,
                                additional_constraints="sensor ids of sensor_ids; [] = none")
        p = self.declare_parameter(EXCLUDED, None, d)
        if p.type_ == Parameter.Type.NOT_SET:  # shown as what it is: no id
            self.set_parameters([Parameter(EXCLUDED, Parameter.Type.STRING_ARRAY, [])])
        ids = excluded_value(p)
        if isinstance(ids, str):
            raise ConfigError(f"excluded_sensors: {ids}")
        self._given_excluded = ids
        return ids

    def _check_excluded(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse an excluded_sensors value that is not a list of the array's ids."""
        for p in params:
            if p.name != EXCLUDED:
                continue
            ids = excluded_value(p)
            if isinstance(ids, str):
                return SetParametersResult(successful=False, reason=ids)
            if self.engine is None:  # not configured yet: configure checks the ids
                continue
            unknown = sorted(set(ids) - set(self.config.sensor_ids))
            if unknown:
                return SetParametersResult(successful=False, reason=(
                    f"unknown sensor id(s) {', '.join(unknown)}; the ids are "
                    f"{', '.join(self.config.sensor_ids)}"))
        return SetParametersResult(successful=True)

    def _excluded_changed(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == EXCLUDED and not self._syncing:
                ids = excluded_value(p)
                assert not isinstance(ids, str)  # _check_excluded refused it otherwise
                self._user_excluded = list(dict.fromkeys(ids))
                if self.engine is not None:
                    self._set_excluded(ids)

    def _set_excluded(self, wanted: list[str]) -> None:
        """excluded_sensors set from outside: exclude the new ids by hand, readmit the ids
        taken out."""
        engine = self.engine
        now = set(engine.excluded_ids)
        out = engine.exclude_by_hand([s for s in wanted if s not in now])
        back = engine.readmit([s for s in now if s not in wanted])
        log = self.get_logger()
        if out:
            log.warning(f"excluded by hand: {', '.join(out)}; mode {engine.mode}")
        if back:
            self._last_seen[[self.config.sensor_ids.index(s) for s in back]] = \
                time.monotonic()
            how = " (compensation states restarted, learnt again after a probation)" \
                if engine.filter is not None else ""
            log.warning(f"readmitted: {', '.join(back)}{how}; mode {engine.mode}")
        self._mode = engine.mode
        stale = self._stale(time.monotonic()) if self._active else frozenset(range(engine.n))
        if self._active:
            self.outputs.diagnostics(self._diagnostics_stamp(), engine.status(), stale=stale)
        # the parameter shows the set as the engine holds it (sorted, once each)
        self._shown_excluded = None  # type: ignore[assignment]
        self._fault_state_key = None
        self._publish_fault_state(stale)

    def _report(self, res: StepResult) -> None:
        """One log line per event and per change of redundancy mode; for rejected epochs and
        epochs with silent sensors, the first of each kind at once, then one a second."""
        log = self.get_logger()
        for ev in res.events:
            log.warning(f"event: {event_text(ev)}")
        if self.engine.time_restarts != self._restarts_logged:
            self._restarts_logged = self.engine.time_restarts
            log.warning(restart_text(self.engine))
        if self.engine.noise.warning and not self._noise_warned:
            self._noise_warned = True  # once: the summary diagnostic keeps saying it
            log.warning(self.engine.noise.warning)
        if res.mode != self._mode:
            grouped = self.config.group_index is not None
            log.warning(
                f"redundancy mode: {self._mode} -> {res.mode} "
                f"({mode_text(res.mode, grouped)}); excluded: "
                f"{', '.join(self.engine.excluded_ids) or 'none'}"
            )
            self._mode = res.mode
        if not res.accepted:
            count = sum(self.engine.rejected.values())
            text = f"rejected epoch at {res.stamp_ns * 1e-9:.6f} s: {res.reason} ({count} so far)"
            new_kinds = self.engine.rejected.keys() - self._kinds_logged
            if new_kinds:
                self._kinds_logged |= new_kinds
                log.warning(text)
            else:
                log.warning(text, throttle_duration_sec=1.0)
        elif res.reason:  # accepted without some sensors (missing, NaN or inf readings)
            text = f"epoch at {res.stamp_ns * 1e-9:.6f} s: {res.reason}"
            silent = {f"silent {k}" for k in self.engine.missing}
            if silent - self._kinds_logged:
                self._kinds_logged |= silent
                log.warning(text)
            else:
                log.warning(text, throttle_duration_sec=1.0)

    # ----------------------------------------------------------------------------- timers
    def _no_input_yet(self) -> str:
        return f"no input yet on {self.config.rates_topic}"

    def _tick_period(self) -> float:
        return max(0.005, 0.25 / self.diagnostics_rate)

    def _stale(self, now: float) -> frozenset[int]:
        """Sensors without a finite reading for longer than stale_timeout (wall clock)."""
        if now - self._last_seen.min() <= self.stale_timeout:
            return _NONE  # the usual case, checked without building a set
        old = np.flatnonzero(now - self._last_seen > self.stale_timeout)
        return frozenset(int(i) for i in old)

    def _on_tick(self) -> None:
        """Diagnostics from wall time when the input is silent (so STALE shows), at most
        `diagnostics_rate` a second; the latency status every LATENCY_PERIOD."""
        now = time.monotonic()
        if self.latency_status and now - self._last_latency >= LATENCY_PERIOD:
            self._publish_latency(now - self._last_latency)
            self._last_latency = now
        if now - self._last_diag < 1.2 / self.diagnostics_rate:
            return
        since = now - (self._last_msg if self._last_msg is not None else self._started)
        problem = ""
        refused = now - max(self._last_accepted, self._started)
        if self._last_msg is None:
            problem = self._no_input_yet()
        elif since > self.stale_timeout:
            problem = f"no input for {since:.1f} s on {self.config.rates_topic}"
        elif self._last_msg is not None and refused > self.stale_timeout:
            # messages come, none is taken: no rate goes out, whatever the states say
            problem = (f"no epoch taken for {refused:.1f} s, no rate: every input refused "
                       f"({self._refusal})")
        stale = self._stale(now) if self._last_msg is not None else frozenset(
            range(self.engine.n))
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
        """One DiagnosticArray on /diagnostics with the status 'NODE: latency': how late the
        fdi/imu messages of the last period went out, from their stamps and from the
        node's taking of the input, and the same since the start (a separate message, so
        the stamp-scheduled diagnostics stay those that replay writes)."""
        recent = self.latency.roll()
        stamp, take = recent["stamp_to_publish"], recent["take_to_publish"]
        total = self.latency.total["stamp_to_publish"]

        def ms(x: float) -> str:
            return f"{1e3 * x:.3f}"

        values: list[tuple[str, str]] = [("fdi/imu published", str(take.count)),
                                         ("period (s)", f"{period:.2f}")]
        for label, meter in (("stamp to publish", stamp), ("take to publish", take)):
            if meter.count:
                values += [(f"{label} p50 (ms)", ms(meter.percentile(50.0))),
                           (f"{label} p99 (ms)", ms(meter.percentile(99.0))),
                           (f"{label} max (ms)", ms(meter.max_s))]
        if total.count:
            values += [("since start: fdi/imu published", str(total.count)),
                       ("since start: stamp to publish p99 (ms)", ms(total.percentile(99.0))),
                       ("since start: stamp to publish max (ms)", ms(total.max_s)),
                       ("stamps ahead of this clock", str(total.ahead))]
        if not take.count:
            message = f"no fdi/imu in the last {period:.1f} s"
        elif stamp.count:
            message = (f"stamp to fdi/imu p99 {ms(stamp.percentile(99.0))} ms over the last "
                       f"{period:.1f} s")
        else:
            message = (f"take to fdi/imu p99 {ms(take.percentile(99.0))} ms over the last "
                       f"{period:.1f} s (the stamps are not this clock's time)")
        name = f"{self.status_prefix}: latency"
        now_ns = self._diagnostics_stamp()
        self.sink.write(DIAGNOSTICS_TOPIC, now_ns, diagnostic_array(
            now_ns, [Status(OK, name, message, self.hardware_prefix + self.config.frame_id,
                            values)]))

    def _on_change(self, name: str, value: Any) -> None:
        """Run-time changes of the writable parameters (validated before this is called)."""
        if name == "diagnostics_rate":
            self.diagnostics_rate = float(value)
            if self.engine is None:  # managed, not configured: configure reads it
                return
            self.outputs.set_diagnostics_rate(self.diagnostics_rate)
            if self._timer is not None:
                self.destroy_timer(self._timer)
                self._timer = self.create_timer(self._tick_period(), self._on_tick,
                                                clock=self._steady)
        elif name == "stale_timeout":
            self.stale_timeout = float(value)
        elif name == "events_file":
            self.events_file = str(value)
        elif name == "latency_status":
            self.latency_status = bool(value)
            self._last_latency = time.monotonic()
        self.get_logger().info(f"parameter {name} set to {value!r}")

    # --------------------------------------------------------------------------- shutdown
    def summary(self) -> dict[str, Any]:
        """The events JSON (replay --events' format) plus the messages received, the rates
        published and the latency totals."""
        return {**self.engine.summary(), "received": self.received,
                **({"middleware_lost": self.middleware_lost} if self.middleware_lost else {}),
                "published_rates": self.sink.rates_published,
                "latency": self.latency.summary()}

    def finish(self) -> int:
        """Log the latency since the start; write the events file, if one is set (called
        once, at shutdown); the exit status: EXIT_WRITE when the events were lost."""
        self.latency.roll()
        if self.sink.rates_published:
            # not the node's logger: the context is shut down by now, and that one would
            # also try /rosout
            rclpy.logging.get_logger(f"{self.get_name()}.latency").info(
                f"{self.sink.rates_published} fdi/imu published; latency from the stamp: "
                f"{self.latency.total['stamp_to_publish'].text()}; from taking the input: "
                f"{self.latency.total['take_to_publish'].text()}")
        if not self.events_file:
            return 0
        path = Path(self.events_file)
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
