"""imu_array_adapter over real DDS: three sensor_msgs/Imu drivers at 200, 250 and 400 Hz with
jittered stamps, through the adapter into fdi_node, in one process; and the installed
executable: --write-params, --help and bad parameters."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import Observer, isolated_context, spin_until
from sensor_msgs.msg import Imu, JointState

from skewed_imu_fdi.core.engine import FdiConfig
from skewed_imu_fdi.core.imu_array import ImuArrayGeometry
from skewed_imu_fdi.io.params import load_parameter_file
from skewed_imu_fdi.nodes.fdi_node import FdiNode
from skewed_imu_fdi.nodes.imu_array_adapter import ImuArrayAdapter, fdi_parameter_file
from skewed_imu_fdi.tools.live_demo import executable, ros_env

SIGMA = 1e-3
NAMES = ["front", "left", "right"]
TOPICS = ["imu/front/data", "imu/left/data", "imu/right/data"]
ORIENTATIONS = [0.0, 0.0, 0.0, 1.0,
                0.3535533905932738, 0.3535533905932738, 0.1464466094067262, 0.8535533905932737,
                -0.2705980500730985, 0.6532814824381882, 0.2705980500730985, 0.6532814824381883]
ADAPTER = {"imu_topics": TOPICS, "imu_names": NAMES, "imu_orientations": ORIENTATIONS,
           "epoch_rate_hz": 200.0, "noise_stddev": SIGMA}
T0 = 1_700_000_000.0


def drivers(duration: float, fault_from: float, seed: int) -> list[tuple[int, int, np.ndarray]]:
    """(stamp ns, IMU, rates in its frame) of three IMU drivers in stamp order: 200, 250 and
    400 Hz, 0.2 ms of jitter, 'left' biased by 20 sigma on every axis from `fault_from`."""
    g = ImuArrayGeometry.from_parameters(NAMES, ORIENTATIONS)
    rng = np.random.default_rng(seed)
    out = []
    for i, rate in enumerate((200.0, 250.0, 400.0)):
        t = np.sort(np.arange(0.0, duration, 1 / rate) + 0.0013 * i
                    + rng.normal(scale=2e-4, size=int(round(duration * rate))))
        w = np.stack([0.5 * np.sin(2.5 * t), 0.3 * np.sin(1.9 * t), 0.2 * np.sin(1.3 * t)], -1)
        m = w @ g.H[3 * i: 3 * i + 3].T + rng.normal(scale=SIGMA, size=(t.size, 3))
        if i == 1:
            m[t >= fault_from] += 20 * SIGMA
        out += [(int(round((T0 + s) * 1e9)), i, v) for s, v in zip(t, m, strict=True)]
    out.sort(key=lambda x: x[0])
    return out


class Drivers(Node):
    def __init__(self, context) -> None:  # noqa: ANN001
        super().__init__("imu_drivers", context=context)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.pubs = [self.create_publisher(Imu, t, qos) for t in TOPICS]

    def publish(self, stamp_ns: int, i: int, v: np.ndarray) -> None:
        msg = Imu()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = f"{NAMES[i]}_imu"
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(float, v)
        msg.orientation_covariance[0] = -1.0
        self.pubs[i].publish(msg)


def feed(executor: SingleThreadedExecutor, pub: Drivers, adapter: ImuArrayAdapter,
         samples: list[tuple[int, int, np.ndarray]], subscribers: int) -> None:
    """Once the drivers and `subscribers` of the adapter's rates are matched, each driver
    sample in turn, taken by the adapter before the next (best effort drops what overflows
    a history; a real driver's pace is the sensor's)."""
    spin_until(executor, lambda: all(p.get_subscription_count() for p in pub.pubs)
               and adapter.rates_pub.get_subscription_count() >= subscribers, 10.0,
               "the adapter's subscriptions and fdi_node's")
    imus = adapter.sync.imus
    for n, (stamp, i, v) in enumerate(samples):
        pub.publish(stamp, i, v)
        deadline = time.monotonic() + 5.0  # then it was lost on the way: go on
        while sum(imu.received for imu in imus) <= n and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)


def test_three_imu_drivers_through_the_adapter_into_fdi_node(ros_domain_id: int,
                                                             tmp_path: Path) -> None:
    g = ImuArrayGeometry.from_parameters(NAMES, ORIENTATIONS)
    params = tmp_path / "fdi.yaml"
    params.write_text(fdi_parameter_file(g, "imu_array", SIGMA, TOPICS))
    fdi_values = load_parameter_file(params, ["fdi_node"])
    samples = drivers(4.0, fault_from=2.0, seed=5)
    with isolated_context(ros_domain_id) as ctx:
        adapter = ImuArrayAdapter(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in ADAPTER.items()])
        fdi = FdiNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in fdi_values.items()])
        observer = Observer(ctx)
        arrays: list[JointState] = []
        observer.create_subscription(JointState, "imu_array/rates", arrays.append,
                                     QoSProfile(depth=10000,
                                                reliability=ReliabilityPolicy.RELIABLE))
        pub = Drivers(ctx)
        executor = SingleThreadedExecutor(context=ctx)
        nodes = (adapter, fdi, observer, pub)
        for node in nodes:
            executor.add_node(node)
        try:
            feed(executor, pub, adapter, samples, subscribers=2)
            total = adapter.sync.epochs
            spin_until(executor, lambda: fdi.received >= adapter.published
                       and len(arrays) >= adapter.published, 10.0,
                       "every epoch of the adapter at fdi_node")
        finally:
            for node in nodes:
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
    assert total >= 0.98 * 4.0 * 200  # best effort on loopback: nearly every sample
    assert all(list(a.name) == list(g.sensor_ids) for a in arrays)
    stamps = np.array([a.header.stamp.sec * 10**9 + a.header.stamp.nanosec for a in arrays])
    assert np.all(np.diff(stamps) % 5_000_000 == 0) and np.all(np.diff(stamps) > 0)
    assert {a.header.frame_id for a in arrays} == {"imu_array"}
    events = [(e.kind, e.sensors, e.stamp_ns / 1e9 - T0) for e in fdi.engine.events]
    assert events and all(t >= 2.0 for *_, t in events), events
    assert [s for k, s, _ in events if k == "isolated"] == [("left/x", "left/y", "left/z")]
    assert not fdi.engine.rejected


def test_write_params_gives_the_fdi_file(ros_domain_id: int, tmp_path: Path) -> None:
    own = tmp_path / "imus.yaml"
    own.write_text(yaml.safe_dump({"imu_array_adapter": {"ros__parameters": ADAPTER}}))
    out = tmp_path / "fdi.yaml"
    proc = subprocess.run(
        [str(executable("imu_array_adapter")), "--write-params", str(out), "--ros-args",
         "--params-file", str(own)], env=ros_env(), capture_output=True, text=True,
        timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text().endswith("\n") and not out.read_text().endswith("\n\n")
    values = load_parameter_file(out)
    config = FdiConfig.from_parameters(values)
    assert config.sensor_ids[:3] == ("front/x", "front/y", "front/z")
    assert config.group_index == (0, 0, 0, 1, 1, 1, 2, 2, 2)
    assert config.model.noise_stddev == SIGMA and not config.warnings
    np.testing.assert_allclose(config.geometry.H,
                               ImuArrayGeometry.from_parameters(NAMES, ORIENTATIONS).H,
                               atol=1e-11)


def test_write_params_without_the_noise_asks_for_it() -> None:
    g = ImuArrayGeometry.from_parameters(NAMES[:2], ORIENTATIONS[:8])
    text = fdi_parameter_file(g, "base_link", 0.0, TOPICS[:2])
    assert "REQUIRED" in text
    values = yaml.safe_load(text)["/**"]["ros__parameters"]
    assert values["noise_stddev"] is None and values["frame_id"] == "base_link"
    assert values["sensor_groups"] == ["front"] * 3 + ["left"] * 3


def test_help_lists_the_parameters() -> None:
    proc = subprocess.run([str(executable("imu_array_adapter")), "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for name in ("imu_topics", "imu_names", "imu_orientations", "epoch_rate_hz", "max_sample_gap",
                 "max_latency", "--write-params"):
        assert name in proc.stdout


@pytest.mark.parametrize(("change", "message"), [
    ({"imu_topics": TOPICS[:2]}, "2 topics for 3 imu_names"),
    ({"imu_orientations": ORIENTATIONS[:8]}, "4 per IMU"),
    ({"imu_orientations": [1.0, 1.0, 1.0, 1.0] + ORIENTATIONS[4:]}, "not a unit quaternion"),
    ({"imu_names": ["a", "a", "b"]}, "duplicate"),
    ({"epoch_rate_hz": -5.0}, "epoch_rate_hz"),
])
def test_bad_parameters_end_in_one_line(ros_domain_id: int, tmp_path: Path, change: dict,
                                        message: str) -> None:
    own = tmp_path / "imus.yaml"
    own.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**ADAPTER, **change}}}))
    proc = subprocess.run(
        [str(executable("imu_array_adapter")), "--ros-args", "--params-file", str(own)],
        env=ros_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert errors and message in errors[0], proc.stderr


def run_adapter(args: list[str], params: dict, tmp_path: Path) -> subprocess.CompletedProcess:
    own = tmp_path / "imus.yaml"
    own.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return subprocess.run([str(executable("imu_array_adapter")), *args, "--ros-args",
                           "--params-file", str(own)], env=ros_env(), capture_output=True,
                          text=True, timeout=60)


def test_one_topic_spelled_two_ways_is_refused(ros_domain_id: int, tmp_path: Path) -> None:
    # one IMU read twice would outvote a healthy one
    proc = run_adapter([], {**ADAPTER, "imu_topics": ["imu/a", "/imu/a", "imu/c"]}, tmp_path)
    assert proc.returncode == 2 and "/imu/a given twice" in proc.stderr, proc.stderr


@pytest.mark.parametrize("target", ["missing_dir/fdi.yaml", "."])
def test_write_params_that_cannot_be_written_ends_in_one_line(
        ros_domain_id: int, tmp_path: Path, target: str) -> None:
    proc = run_adapter(["--write-params", str(tmp_path / target)], ADAPTER, tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "cannot write" in proc.stderr


def test_write_params_with_an_equals_sign(ros_domain_id: int, tmp_path: Path) -> None:
    out = tmp_path / "fdi.yaml"
    proc = run_adapter([f"--write-params={out}"], ADAPTER, tmp_path)
    assert proc.returncode == 0 and out.is_file(), proc.stderr
    proc = run_adapter(["--frobnicate"], ADAPTER, tmp_path)
    assert proc.returncode == 2 and "unrecognized arguments: --frobnicate" in proc.stderr


def test_diagnostics_under_sim_time_before_clock_carry_the_last_sample_stamp(
        ros_domain_id: int) -> None:
    """Under use_sim_time with no /clock yet the node clock reads 0: the adapter's
    /diagnostics (every second of wall time) are stamped with the last IMU sample's stamp,
    not 0, as fdi_node's are."""
    from diagnostic_msgs.msg import DiagnosticArray

    samples = drivers(0.1, fault_from=1.0, seed=6)
    with isolated_context(ros_domain_id) as ctx:
        adapter = ImuArrayAdapter(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in ADAPTER.items()]
            + [Parameter("use_sim_time", value=True)])
        observer = Observer(ctx)
        got: list[DiagnosticArray] = []
        observer.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
        pub = Drivers(ctx)
        executor = SingleThreadedExecutor(context=ctx)
        nodes = (adapter, observer, pub)
        for node in nodes:
            executor.add_node(node)
        try:
            spin_until(executor, lambda: all(p.get_subscription_count() for p in pub.pubs),
                       10.0, "the adapter's subscriptions")
            imus = adapter.sync.imus
            for n, (stamp, i, v) in enumerate(samples):
                pub.publish(stamp, i, v)
                spin_until(executor, lambda n=n: sum(m.received for m in imus) > n, 5.0,
                           "the sample taken")
            assert adapter.get_clock().now().nanoseconds == 0  # no /clock
            spin_until(executor, lambda: got, 5.0, "the adapter's /diagnostics")
        finally:
            for node in nodes:
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
    stamp = got[-1].header.stamp.sec * 10**9 + got[-1].header.stamp.nanosec
    assert stamp == samples[-1][0]
    assert any(st.name == "imu_array_adapter: array" for st in got[-1].status)


@pytest.mark.parametrize("mistake", ["w_first", "reversed_axis"])
def test_a_wrong_mounting_is_a_configuration_error_not_an_isolation(
        ros_domain_id: int, mistake: str) -> None:
    """The README's three IMUs, 'left' written w-first (Eigen's order) or its driver's y
    axis reversed: the adapter names left and the cause within its first second, and no
    epoch reaches fdi_node (nothing isolated, no rate from a wrong mounting)."""
    orientations = list(ORIENTATIONS)
    if mistake == "w_first":
        orientations[4:8] = [ORIENTATIONS[7], *ORIENTATIONS[4:7]]
    g = ImuArrayGeometry.from_parameters(NAMES, orientations)
    fdi_values = yaml.safe_load(fdi_parameter_file(g, "imu_array", SIGMA, TOPICS))[
        "/**"]["ros__parameters"]
    samples = drivers(1.5, fault_from=99.0, seed=7)
    if mistake == "reversed_axis":
        samples = [(s, i, v * np.array([1.0, -1.0, 1.0]) if i == 1 else v)
                   for s, i, v in samples]
    with isolated_context(ros_domain_id) as ctx:
        adapter = ImuArrayAdapter(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in
            {**ADAPTER, "imu_orientations": orientations}.items()])
        fdi = FdiNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in fdi_values.items()])
        pub = Drivers(ctx)
        executor = SingleThreadedExecutor(context=ctx)
        nodes = (adapter, fdi, pub)
        for node in nodes:
            executor.add_node(node)
        try:
            feed(executor, pub, adapter, samples, subscribers=1)
            spin_until(executor, lambda: adapter.mounting.verdict is not None, 5.0,
                       "the mounting check's verdict")
            statuses = {st.name.split(": ")[-1]: st for st in adapter.statuses()}
        finally:
            for node in nodes:
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
    v = adapter.mounting.verdict
    assert v is not None and v.error and v.imu == 1, v
    cause = "w, x, y, z order" if mistake == "w_first" else "its y axis looks reversed"
    assert v.message.startswith("left is mounted otherwise") and cause in v.message
    assert adapter.sync.epochs >= 200  # the verdict came within the first second
    assert adapter.published == 0 and fdi.received == 0 and fdi.engine.events == []
    assert statuses["left"].level == DiagnosticStatus.ERROR
    assert "configuration error" in statuses["left"].message
