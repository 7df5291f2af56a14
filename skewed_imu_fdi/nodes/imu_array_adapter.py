"""imu_array_adapter: k ordinary 3-axis IMUs (sensor_msgs/Imu) made one array on
imu_array/rates, for fdi_node.

    ros2 run skewed_imu_fdi imu_array_adapter --ros-args --params-file IMUS.yaml
    ros2 run skewed_imu_fdi imu_array_adapter --write-params FDI.yaml --ros-args \\
        --params-file IMUS.yaml

Parameters: `imu_topics` (string[k]), `imu_names` (string[k]: the channels are NAME/x,
NAME/y, NAME/z), `imu_orientations` (double[4k]: each IMU frame's orientation in the body
frame, quaternion x, y, z, w), the epoch rate and the pairing tolerances (`IMU_ARRAY_PARAMETERS`;
the pairing rule is :mod:`..core.imu_array`'s). The IMUs are subscribed with sensor-data QoS
(best effort); the array goes out on imu_array/rates (reliable, which best-effort and reliable
subscribers both match) stamped with its epochs, and once a second `/diagnostics` holds one
status per IMU: its rate, the samples it dropped and the epochs it was missing from.

`--write-params FILE` writes the FDI's parameter file for this array (sensor_ids,
sensor_axes, sensor_groups, frame_id and, when given here, noise_stddev) and exits, so that
sensor_axes never has to be computed by hand.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from sensor_msgs.msg import Imu, JointState

from ..core.config import ConfigError
from ..core.imu_array import EpochSynchronizer, ImuArrayGeometry
from ..core.mounting import MountingCheck, MountingGate
from ..io.bags import joint_state
from ..io.messages import stamp_to_ns as stamp_of
from ..topics import RATES_TOPIC
from .common import (
    cdr,
    hardware_prefix,
    run_node,
    status_prefix,
    usage,
    wants_help,
    warm_up_serializers,
)
from .params import declare, unknown_overrides
from .specs import (
    IMU_ARRAY_PARAMETERS,
    read_elsewhere,
)

NODE_NAME = "imu_array_adapter"
PROG = NODE_NAME

def fdi_parameter_file(geometry: ImuArrayGeometry, frame_id: str, noise_stddev: float,
                       topics: Sequence[str]) -> str:
    """The text of the FDI's parameter file for this array (`/**`, so fdi_node, replay and
    simulate all read it)."""
    params: dict[str, Any] = {**geometry.parameters(), "frame_id": frame_id}
    if noise_stddev > 0.0:
        params["noise_stddev"] = float(noise_stddev)
    head = [
        "# The FDI's parameters for an array of "
        f"{len(geometry.imu_names)} IMUs, written by imu_array_adapter --write-params.",
        "# " + ", ".join(f"{n} on {t}" for n, t in zip(geometry.imu_names, topics, strict=True)),
        "# sensor_axes: the columns of each IMU's rotation into the body frame (frame_id);",
        "# sensor_groups: an IMU's three axes fail together.",
    ]
    if noise_stddev <= 0.0:
        head.append("# Set noise_stddev (rad/s, the white noise of one gyro sample) before use:")
        params["noise_stddev"] = None
    body = yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False,
                          default_flow_style=None, width=100)
    if noise_stddev <= 0.0:
        body = body.replace("noise_stddev: null", "noise_stddev: null  # REQUIRED: set it")
    return "\n".join(head) + "\n" + body


class ImuArrayAdapter(Node):
    """Subscribes to the IMUs, interpolates them to common epochs, publishes the array."""

    def __init__(self, node_name: str = NODE_NAME, *, write_params: Path | None = None,
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        values = declare(self, IMU_ARRAY_PARAMETERS)
        missing = [s.name for s in IMU_ARRAY_PARAMETERS[:3] if s.name not in values]
        if missing:
            raise ConfigError(f"missing parameter(s): {', '.join(missing)} (see "
                              f"{PROG} --help)")
        own = {s.name: values.get(s.name, s.default) for s in IMU_ARRAY_PARAMETERS}
        log = self.get_logger()
        #: parameters given that no executable of the package takes (a typo), ignored
        self.ignored_parameters = unknown_overrides(self, read_elsewhere("imu_array_adapter"))
        for name in self.ignored_parameters:
            log.warning(f"unknown parameter '{name}' ignored")
        topics = [str(t) for t in own["imu_topics"]]
        self.geometry = ImuArrayGeometry.from_parameters(own["imu_names"],
                                                         own["imu_orientations"],
                                                         own["orientation_format"])
        if len(topics) != len(self.geometry.imu_names):
            raise ConfigError(f"imu_topics has {len(topics)} topics for "
                              f"{len(self.geometry.imu_names)} imu_names")
        resolved = [self.resolve_topic_name(t) for t in topics]
        twice = sorted({t for t in resolved if resolved.count(t) > 1})
        if twice:  # one IMU read twice would outvote a healthy one
            spelled = [t for t, r in zip(topics, resolved, strict=True) if r in twice]
            raise ConfigError(f"imu_topics: {', '.join(twice)} given twice (as "
                              f"{', '.join(spelled)})")
        self.frame_id = str(own["frame_id"])
        self.topics = topics
        self.executor_kind = str(own["executor"])  # read by run_node
        self.written: Path | None = None
        if write_params is not None:
            text = fdi_parameter_file(self.geometry, self.frame_id, float(own["noise_stddev"]),
                                      topics)
            try:
                write_params.write_text(text, encoding="utf-8")
            except OSError as exc:
                raise ConfigError(f"cannot write {write_params}: {exc.strerror}") from None
            self.written = write_params
            log.info(f"wrote {write_params} ({len(self.geometry.sensor_ids)} sensors)")
            return
        self.sync = EpochSynchronizer(
            len(topics), float(own["epoch_rate_hz"]), max_sample_gap=float(own["max_sample_gap"]),
            max_latency=float(own["max_latency"]), start_wait=float(own["start_wait"]))
        depth = int(own["qos_depth"])
        sensor_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=depth,
            reliability=qos_profile_sensor_data.reliability,
            durability=qos_profile_sensor_data.durability)
        self.ids = list(self.geometry.sensor_ids)
        self.mounting = MountingGate(MountingCheck(
            self.geometry.imu_names, self.geometry.quaternions, float(own["noise_stddev"])))
        self.rates_pub = self.create_publisher(JointState, RATES_TOPIC, QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=depth,
            reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.published = 0
        self._last_stamp_ns = 0  # the last IMU sample's, for /diagnostics before /clock
        self._reported = [(0, 0, 0, 0)] * len(topics)  # per IMU at the last report
        self._reported_epochs = 0
        warm_up_serializers(joint_state(1, self.frame_id, self.ids, [0.0] * len(self.ids)))
        self._subscriptions_ = [
            self.create_subscription(Imu, topic, self._callback(i), sensor_qos)
            for i, topic in enumerate(topics)]
        # steady: the report comes every second of wall time, under use_sim_time too
        self._timer = self.create_timer(1.0, self._report,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        log.info(f"{len(topics)} IMUs ({', '.join(self.geometry.imu_names)}) to "
                 f"{len(self.ids)} channels on {RATES_TOPIC} at {own['epoch_rate_hz']:g} Hz")

    def _callback(self, i: int):  # noqa: ANN202 (an rclpy callback)
        def on_imu(msg: Imu) -> None:
            w = msg.angular_velocity
            stamp_ns = stamp_of(msg.header.stamp)
            self._last_stamp_ns = stamp_ns
            for stamp, readings in self.sync.add(i, stamp_ns, (w.x, w.y, w.z)):
                for s, r in self.mounting.push(stamp, readings):
                    self.rates_pub.publish(cdr(joint_state(s, self.frame_id, self.ids, r)))
                    self.published += 1
                self._tell_mounting()
        return on_imu

    def _tell_mounting(self) -> None:
        """The mounting check's verdict in the log, once: an ERROR naming the IMU."""
        v = self.mounting.verdict
        if v is None or self.mounting.told:
            return
        self.mounting.told = True
        if v.error:
            self.get_logger().error(f"configuration error: {v.message}")
        else:
            self.get_logger().info(f"mounting check: {v.message}")

    def statuses(self) -> list[DiagnosticStatus]:
        """One status per IMU since the last report: OK, WARN when it dropped samples, was
        missing from epochs or sends fewer samples than epoch_rate_hz epochs, STALE when it sent
        nothing; then the array's: ERROR when IMUs send and no epoch goes out."""
        out = []
        rate = 1e9 / self.sync.period_ns
        for i, (name, topic, imu) in enumerate(zip(self.geometry.imu_names, self.topics,
                                                   self.sync.imus, strict=True)):
            now = (imu.received, imu.dropped_backwards, imu.dropped_jumps, imu.epochs_missing)
            d = [a - b for a, b in zip(now, self._reported[i], strict=True)]
            self._reported[i] = now
            v = self.mounting.verdict
            if v is not None and v.error and v.imu in (i, None):
                level, text = DiagnosticStatus.ERROR, f"configuration error: {v.message}"
            elif d[0] == 0:
                level, text = DiagnosticStatus.STALE, "no samples in the last second"
            elif d[1] or d[2] or d[3]:
                level, text = DiagnosticStatus.WARN, (
                    f"{d[1] + d[2]} samples dropped, missing from {d[3]} epochs")
            elif d[0] < 0.9 * rate:
                level, text = DiagnosticStatus.WARN, (
                    f"{d[0]} samples a second for {rate:g} epochs: epoch_rate_hz above this IMU's "
                    "rate stretches it between samples (set epoch_rate_hz to the slowest IMU's)")
            else:
                level, text = DiagnosticStatus.OK, "interpolated into every epoch"
            out.append(DiagnosticStatus(
                level=level, name=f"{status_prefix(self)}: {name}",
                message=text, hardware_id=hardware_prefix(self) + name, values=[
                    KeyValue(key="topic", value=topic),
                    KeyValue(key="samples_per_s", value=str(d[0])),
                    KeyValue(key="dropped_not_after_last", value=str(d[1])),
                    KeyValue(key="dropped_jumps_ahead", value=str(d[2])),
                    KeyValue(key="epochs_missing", value=str(d[3])),
                    KeyValue(key="samples", value=str(now[0])),
                ]))
        epochs = self.published - self._reported_epochs
        self._reported_epochs = self.published
        sending = any(st.level != DiagnosticStatus.STALE for st in out)
        if epochs == 0 and sending:
            level, text = DiagnosticStatus.ERROR, (
                "IMUs send, but no epoch went out in the last second (their stamps do not "
                "meet: check the drivers' clocks)")
        elif epochs == 0:
            level, text = DiagnosticStatus.STALE, "no IMU sends"
        else:
            level, text = DiagnosticStatus.OK, f"{epochs} epochs in the last second"
        out.append(DiagnosticStatus(
            level=level, name=f"{status_prefix(self)}: array", message=text,
            hardware_id=hardware_prefix(self) + self.frame_id, values=[
                KeyValue(key="epochs_per_s", value=str(epochs)),
                KeyValue(key="epoch_rate_hz", value=f"{rate:g}"),
                KeyValue(key="epochs", value=str(self.published)),
                KeyValue(key="skipped_epochs", value=str(self.sync.skipped)),
            ]))
        return out

    def diagnostics_stamp(self) -> int:
        """The node's clock, as diagnostic_updater stamps; under use_sim_time before the
        first /clock (which reads 0) the last IMU sample's stamp, else the system clock."""
        return self.get_clock().now().nanoseconds or self._last_stamp_ns or time.time_ns()

    def _report(self) -> None:
        msg = DiagnosticArray(status=self.statuses())
        stamp = self.diagnostics_stamp()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        self.diagnostics_pub.publish(msg)


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    user = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    if wants_help(argv):
        print(usage(__doc__, [("parameters", IMU_ARRAY_PARAMETERS)]))
        return 0
    write: Path | None = None
    given = [a for a in user if a.startswith("--write-params=")]
    if given:
        i = argv.index(given[0])
        argv[i : i + 1] = ["--write-params", given[0].split("=", 1)[1]]
        user = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "--write-params" in user:
        i = argv.index("--write-params")
        if i + 1 >= len(argv) or not argv[i + 1] or argv[i + 1].startswith("-"):
            print(f"{PROG}: error: --write-params needs a FILE", file=sys.stderr)
            return 2
        write = Path(argv[i + 1])
        del argv[i : i + 2]
    unknown = [a for a in (argv[: argv.index("--ros-args")] if "--ros-args" in argv
                           else argv)[1:]]
    if unknown:
        print(f"{PROG}: error: unrecognized arguments: {' '.join(unknown)} (see --help)",
              file=sys.stderr)
        return 2
    return run_node(PROG, lambda: ImuArrayAdapter(write_params=write), argv,
                    until=(lambda node: node.written is not None) if write else None)


if __name__ == "__main__":
    sys.exit(main())
