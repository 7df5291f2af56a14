"""Values at the edges of what the FDI takes, through the installed executables (fdi_node
over real DDS in the test's own domain, replay as a process): a clock that goes back,
parameters at and beyond their bounds, an array too large, YAML's booleans for on/off, lost
messages, parallel axes, files the node must write, foreign frames, bags whose metadata or
summary is wrong."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import SCENARIOS, Observer, isolated_context, spin_until
from sensor_msgs.msg import JointState

from helpers import SIGMA, T0_NS, config
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.engine_report import restart_text
from skewed_imu_fdi.core.input_gate import RESTART_EPOCHS
from skewed_imu_fdi.core.isolability import isolability
from skewed_imu_fdi.io.bags import JOINT_STATE_TYPE, BagWriter, joint_state
from skewed_imu_fdi.tools.live_demo import Child, executable, ros_env

DOUBLE_FAULT = SCENARIOS / "double_fault_dodecahedron6.yaml"
GEOMETRY = yaml.safe_load(DOUBLE_FAULT.read_text())["/**"]["ros__parameters"]
IDS = list(GEOMETRY["sensor_ids"])
AXES = np.reshape(GEOMETRY["sensor_axes"], (-1, 3))
MS = 1_000_000
READY = "listening on /imu_array/rates"


def write_params(path: Path, **values: object) -> Path:
    params = {k: v for k, v in {**GEOMETRY, **values}.items() if v is not None}
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return path


def epoch(stamp_ns: int, *, frame: str = "imu_array", position: bool = False) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.header.frame_id = frame
    msg.name = IDS
    rng = np.random.default_rng(stamp_ns % 2**32)
    msg.velocity = (AXES @ [0.1, 0.0, 0.0] + rng.normal(scale=GEOMETRY["noise_stddev"],
                                                         size=len(IDS))).tolist()
    if position:
        msg.position = [0.0] * len(IDS)
    return msg


@contextmanager
def live_fdi(domain: int, params: Path, *extra: str) -> Iterator[tuple[Child, Any]]:
    """fdi_node (installed) on `params`, and a test node with a rates publisher, an observer
    of its outputs and an executor, once the node listens and the publisher is matched."""
    fdi = Child("fdi_node", [str(executable("fdi_node")), "--ros-args", "--params-file",
                             str(params), *extra], ros_env(), None)
    try:
        fdi.wait_for(READY, 30.0)
        with isolated_context(domain) as ctx:
            node = Node("test_edges", context=ctx)
            obs = Observer(ctx)
            pub = node.create_publisher(JointState, "imu_array/rates",
                                        QoSProfile(depth=1000,
                                                   reliability=ReliabilityPolicy.RELIABLE))
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)
            executor.add_node(obs)
            spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20.0, "fdi_node")
            spin_until(executor, lambda: obs.count_publishers("fdi/imu") >= 1, 20.0, "fdi/imu")
            try:
                yield fdi, (node, obs, pub, executor)
            finally:
                executor.shutdown()
                obs.destroy_node()
                node.destroy_node()
    finally:
        if fdi.proc.poll() is None:
            fdi.stop()


def publish(ros: Any, msgs: list[JointState], *, paced: bool = True) -> None:
    """Publish, spinning between messages (paced: about as fast as the node takes them)."""
    _node, _obs, pub, executor = ros
    for msg in msgs:
        pub.publish(msg)
        if paced:
            executor.spin_once(timeout_sec=0.0005)


def set_parameter(ros: Any, name: str, value: Any) -> tuple[bool, str]:
    """Set one of fdi_node's parameters as `ros2 param set` does: (successful, reason)."""
    node, _obs, _pub, executor = ros
    client = node.create_client(SetParameters, "/fdi_node/set_parameters")
    spin_until(executor, client.service_is_ready, 20.0, "the parameter service")
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()]))
    spin_until(executor, future.done, 20.0, f"setting {name}")
    [result] = future.result().results
    node.destroy_client(client)
    return result.successful, result.reason


def run_replay(bag: Path, params: Path, *extra: str, timeout: float = 120.0
               ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(executable("replay")), str(bag), "--params-file", str(params),
                           *extra], env=ros_env(), capture_output=True, text=True,
                          timeout=timeout)


def write_bag(path: Path, stamps: list[int], *, frame: str = "imu_array",
              ids: list[str] | None = None, axes: np.ndarray | None = None,
              seed: int = 4) -> Path:
    ids = ids or IDS
    H = AXES if axes is None else axes
    rng = np.random.default_rng(seed)
    with BagWriter(path) as bag:
        bag.add_topic("/imu_array/rates", JOINT_STATE_TYPE)
        for s in stamps:
            v = H @ [0.1, 0.0, 0.0] + rng.normal(scale=GEOMETRY["noise_stddev"], size=len(ids))
            bag.write("/imu_array/rates", s, joint_state(s, frame, ids, v))
    return path


# ------------------------------------------------------------------ a clock that goes back
def test_a_clock_that_goes_back_starts_a_new_time_base() -> None:
    engine = FdiEngine(config("dodecahedron6"))
    rng = np.random.default_rng(1)
    M = rng.normal(scale=SIGMA, size=(1400, 6))
    engine.exclude_by_hand(["gyro_3"])
    back = 3600 * 10**9
    out, restarts = [], []
    for j in range(1400):
        stamp = T0_NS + j * 5 * MS - (back if j >= 600 else 0)
        if j == 300:  # one late message alone stays an outlier
            stamp -= 2_000 * MS
        out.append(engine.step_array(stamp, M[j]))
        restarts.append(engine.time_restarts)
    assert not out[300].accepted and out[301].accepted and restarts[599] == 0
    k = 600 + RESTART_EPOCHS - 1  # the epoch that confirms the step
    assert not any(r.accepted for r in out[600:k])
    assert "behind the stream" in out[600].reason
    assert out[k].accepted and out[k].rate is not None  # within 1 s: at once
    assert engine.time_restarts == 1 and "went back 3599.99 s" in restart_text(engine)
    assert all(r.accepted and r.rate is not None for r in out[k:])
    assert engine.excluded_ids == ["gyro_3"]  # exclusions stay
    assert engine.summary()["time_restarts"] == 1


def test_live_a_clock_that_goes_back_is_followed_and_said(ros_domain_id: int,
                                                          tmp_path: Path) -> None:
    params = write_params(tmp_path / "p.yaml", diagnostics_rate=50.0)
    with live_fdi(ros_domain_id, params) as (fdi, ros):
        _node, obs, _pub, executor = ros
        publish(ros, [epoch(T0_NS + i * MS) for i in range(300)])
        spin_until(executor, lambda: len(obs.rate_stamps) >= 250, 20.0, "the first rates")
        new = T0_NS - 3600 * 10**9  # a driver restarted with its clock an hour earlier
        publish(ros, [epoch(new + i * MS) for i in range(1500)])
        spin_until(executor, lambda: any(s >= new and s < T0_NS for s in obs.rate_stamps),
                   20.0, "a rate on the new time base")
        first = min(s for s in obs.rate_stamps if s < T0_NS)
        assert first - new <= 10**9  # rates back within 1 s of the new base
        fdi.wait_for(r"the clock went back 3600\.3 s", 10.0)
        key = "clock went back (time base restarted)"
        spin_until(executor, lambda: key in obs.last_array(), 20.0, "the restart's count")
        level, msg, values = obs.last_snapshot().statuses["fdi_node: array"]
        assert level == 0 and values[key] == "1", msg


def test_live_the_summary_is_never_ok_while_every_epoch_is_refused(ros_domain_id: int,
                                                                   tmp_path: Path) -> None:
    params = write_params(tmp_path / "p.yaml", stale_timeout=0.2)
    with live_fdi(ros_domain_id, params) as (_fdi, ros):
        _node, obs, _pub, executor = ros
        publish(ros, [epoch(T0_NS + i * MS) for i in range(100)])
        spin_until(executor, lambda: len(obs.rate_stamps) >= 90, 20.0, "the first rates")
        stuck = epoch(T0_NS + 99 * MS)  # the same stamp again and again: nothing is taken
        deadline = time.monotonic() + 20.0

        def refused() -> bool:
            snap = obs.last_snapshot()
            st = snap.statuses["fdi_node: array"] if snap else None
            return st is not None and st[0] == 2 and "no epoch taken" in st[1]

        while not refused():
            assert time.monotonic() < deadline, "no ERROR while every epoch is refused"
            publish(ros, [stuck] * 5)
        assert "duplicate stamp" in obs.last_snapshot().statuses["fdi_node: array"][1]


# --------------------------------------------------------------- parameters at their bounds
@pytest.mark.parametrize(("values", "needle"), [
    ({"diagnostics_rate": 1e-300}, "parameter 'diagnostics_rate' is 1e-300, must be >= 0.01"),
    ({"diagnostics_rate": 1e-11}, "must be >= 0.01"),
    ({"threshold_scale": 1e300}, "parameter 'threshold_scale' is 1e+300, must be <= 1e+06"),
    ({"max_gap": 1e300}, "parameter 'max_gap' is 1e+300, must be <= 3600"),
    ({"events_file": "/proc/nope/x.json"}, "events_file /proc/nope/x.json is not writable"),
])
def test_fdi_node_refuses_values_beyond_their_bounds(ros_domain_id: int, tmp_path: Path,
                                                     values: dict[str, Any], needle: str
                                                     ) -> None:
    params = write_params(tmp_path / "p.yaml", **values)
    proc = subprocess.run([str(executable("fdi_node")), "--ros-args", "--params-file",
                           str(params)], env=ros_env(), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("fdi_node: error: ") and needle in last, proc.stderr


def test_live_run_time_values_beyond_their_bounds_are_refused_and_the_node_goes_on(
        ros_domain_id: int, tmp_path: Path) -> None:
    params = write_params(tmp_path / "p.yaml")
    with live_fdi(ros_domain_id, params) as (fdi, ros):
        # (rclpy's own range check of the descriptor speaks first where there is one)
        for name, value, needle in (("diagnostics_rate", 1e-300, "Min: 0.01"),
                                    ("diagnostics_rate", 1e-11, "Min: 0.01"),
                                    ("stale_timeout", 1e-300, "Min: 0.001"),
                                    ("events_file", "/proc/nope/x.json", "not writable")):
            ok, reason = set_parameter(ros, name, value)
            assert not ok and needle in reason, (name, reason)
        assert set_parameter(ros, "diagnostics_rate", 0.01) == (True, "")
        _node, obs, _pub, executor = ros
        publish(ros, [epoch(T0_NS + i * MS) for i in range(50)])
        spin_until(executor, lambda: len(obs.rate_stamps) >= 40, 20.0, "rates after the sets")
        assert fdi.proc.poll() is None


def test_the_events_lost_at_exit_is_a_failing_exit(ros_domain_id: int, tmp_path: Path) -> None:
    folder = tmp_path / "out"
    params = write_params(tmp_path / "p.yaml", events_file=str(folder / "events.json"))
    fdi = Child("fdi_node", [str(executable("fdi_node")), "--ros-args", "--params-file",
                             str(params)], ros_env(), None)
    try:
        fdi.wait_for(READY, 30.0)
        shutil.rmtree(folder)
        folder.write_text("a file where the folder was")  # the events cannot be written now
        rc = fdi.stop()
    finally:
        if fdi.proc.poll() is None:
            fdi.stop()
    assert rc == 1
    assert any("cannot write" in line and "the events are lost" in line for line in fdi.lines)


def test_threshold_scale_says_what_it_costs() -> None:
    params = {**{k: GEOMETRY[k] for k in ("sensor_ids", "sensor_axes", "noise_stddev")}}
    assert FdiConfig.from_parameters({**params, "threshold_scale": 2.0}).warnings == ()
    [w] = FdiConfig.from_parameters({**params, "threshold_scale": 1e4}).warnings
    assert w.startswith("threshold_scale 10000 raises every threshold 10000 times")
    mdf, base = (float(x.split(" σ")[0]) for x in w.split("from ")[1].split("against "))
    assert 1.4 < base < 1.7 and 80 < mdf / base < 120  # about √1e4


# --------------------------------------------------------------------------- a huge array
def test_a_huge_array_is_refused_at_once(ros_domain_id: int, tmp_path: Path) -> None:
    n = 1000
    rng = np.random.default_rng(0)
    H = rng.normal(size=(n, 3))
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    params = write_params(tmp_path / "p.yaml", sensor_ids=[f"g{i}" for i in range(n)],
                          sensor_axes=H.ravel().tolist())
    bag = write_bag(tmp_path / "bag", [T0_NS + i * MS for i in range(3)])
    for cmd in ([str(executable("fdi_node")), "--ros-args", "--params-file", str(params)],
                [str(executable("replay")), str(bag), "--params-file", str(params)]):
        t = time.monotonic()
        proc = subprocess.run(cmd, env=ros_env(), capture_output=True, text=True, timeout=60)
        assert time.monotonic() - t < 30.0
        assert proc.returncode != 0
        last = proc.stderr.strip().splitlines()[-1]
        assert "1000 sensors: at most 32 with max_simultaneous_faults 2" in last, proc.stderr


# ------------------------------------------------------------------ YAML booleans for on/off
@pytest.mark.parametrize("text", ["on", "'on'", "true", "yes", "off", "'off'", "false"])
def test_replay_takes_compensation_on_off_as_yaml_writes_it(ros_domain_id: int,
                                                            tmp_path: Path, text: str
                                                            ) -> None:
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": GEOMETRY}})
                      .replace("ros__parameters:\n", f"ros__parameters:\n    compensation: "
                               f"{text}\n"))
    bag = write_bag(tmp_path / "bag", [T0_NS + i * MS for i in range(200)])
    proc = run_replay(bag, params, "--events", str(tmp_path / "e.json"), "-q")
    assert proc.returncode == 0, proc.stderr
    want = text.strip("'") in ("on", "true", "yes")
    assert json.loads((tmp_path / "e.json").read_text())["compensation"] is want


def test_fdi_node_takes_an_unquoted_on(ros_domain_id: int, tmp_path: Path) -> None:
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": GEOMETRY}})
                      .replace("ros__parameters:\n", "ros__parameters:\n    compensation: on\n"))
    for extra in ((), ("-p", "compensation:=on")):
        fdi = Child("fdi_node", [str(executable("fdi_node")), "--ros-args", "--params-file",
                                 str(params), *extra], ros_env(), None)
        try:
            fdi.wait_for(READY, 30.0)
        finally:
            assert fdi.stop() == 0


# ------------------------------------------------------------------------- lost messages
def test_replay_counts_the_messages_lost(ros_domain_id: int, tmp_path: Path) -> None:
    # (the period is learned from the first PERIOD_INTERVALS intervals, kept whole here)
    keep = [i for i in range(2000) if not (500 <= i < 530 or (i > 100 and i % 97 == 5))]
    bag = write_bag(tmp_path / "bag", [T0_NS + i * MS for i in keep])
    lost = 2000 - len(keep)
    params = write_params(tmp_path / "p.yaml")
    proc = run_replay(bag, params, "--events", str(tmp_path / "e.json"))
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "e.json").read_text())["lost_messages"] == lost
    assert f"messages lost (from the stamps): {lost}" in proc.stdout


def test_live_a_burst_counts_what_it_lost(ros_domain_id: int, tmp_path: Path) -> None:
    events = tmp_path / "e.json"
    # (max_gap above the burst's span: every loss is a loss, none a gap)
    params = write_params(tmp_path / "p.yaml", events_file=str(events), qos_depth=10,
                          max_gap=60.0)
    with live_fdi(ros_domain_id, params) as (fdi, ros):
        _node, obs, _pub, executor = ros
        n = 5000  # a sensor running, then a burst faster than the node takes it
        publish(ros, [epoch(T0_NS + i * MS) for i in range(200)])
        spin_until(executor, lambda: len(obs.rate_stamps) >= 150, 20.0, "the first rates")
        publish(ros, [epoch(T0_NS + i * MS) for i in range(200, n)], paced=False)
        spin_until(executor, lambda: bool(obs.rate_stamps) and
                   max(obs.rate_stamps) >= T0_NS + (n - 1) * MS - 10**8, 30.0, "the burst")
        time.sleep(0.5)  # (nothing to wait on: the last rates in flight)
        executor.spin_once(timeout_sec=0.1)
        assert fdi.stop() == 0
    summary = json.loads(events.read_text())
    span = (max(obs.rate_stamps) - min(obs.rate_stamps)) // MS + 1
    assert summary["lost_messages"] > 0
    # every epoch between the first and the last taken is either taken or counted lost
    assert summary["samples"] + summary["lost_messages"] >= span


# ---------------------------------------------------------------- parallel and antiparallel
def test_parallel_axes_are_seen_and_the_mode_claims_only_detection(ros_domain_id: int,
                                                                  tmp_path: Path) -> None:
    H = np.vstack([np.eye(3), np.eye(3)])
    H[4] *= -1.0  # antiparallel too
    params = write_params(tmp_path / "p.yaml", sensor_axes=H.ravel().tolist())
    cfg = FdiConfig.from_parameters(yaml.safe_load(params.read_text())["/**"]["ros__parameters"])
    notes = isolability(cfg.geometry).notes
    assert "gyro_1/gyro_4: parallel axes" in notes and "gyro_2/gyro_5: antiparallel axes" in notes
    assert FdiEngine(cfg).mode == "detection_only"
    bag = write_bag(tmp_path / "bag", [T0_NS + i * MS for i in range(300)], axes=H)
    proc = run_replay(bag, params)
    assert proc.returncode == 0, proc.stderr
    assert "gyro_1/gyro_4, gyro_2/gyro_5, gyro_3/gyro_6 have parallel parity columns" in \
        proc.stderr
    assert "redundancy mode: detection_only" in proc.stdout


# ---------------------------------------------------------------------------- frames
def test_replay_warns_once_per_foreign_frame(ros_domain_id: int, tmp_path: Path) -> None:
    stamps = [T0_NS + i * MS for i in range(300)]
    bag = tmp_path / "bag"
    rng = np.random.default_rng(2)
    with BagWriter(bag) as w:
        w.add_topic("/imu_array/rates", JOINT_STATE_TYPE)
        for i, s in enumerate(stamps):
            v = AXES @ [0.1, 0.0, 0.0] + rng.normal(scale=GEOMETRY["noise_stddev"], size=6)
            frame = "imu_array" if i < 100 else ("base_link" if i < 200 else "odom")
            w.write("/imu_array/rates", s, joint_state(s, frame, IDS, v))
    proc = run_replay(bag, write_params(tmp_path / "p.yaml"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("input in frame 'base_link', not 'imu_array'") == 1
    assert proc.stderr.count("input in frame 'odom'") == 1
    quiet = run_replay(bag, write_params(tmp_path / "q.yaml", input_frame_id="*"))
    assert "input in frame" not in quiet.stderr


def test_live_warns_once_per_foreign_frame_and_for_position(ros_domain_id: int,
                                                            tmp_path: Path) -> None:
    with live_fdi(ros_domain_id, write_params(tmp_path / "p.yaml")) as (fdi, ros):
        _node, obs, _pub, executor = ros
        publish(ros, [epoch(T0_NS + i * MS, frame="base_link", position=i >= 50)
                      for i in range(200)])
        spin_until(executor, lambda: len(obs.rate_stamps) >= 150, 20.0, "rates")
        fdi.wait_for("input carries position", 10.0)
    frame = [line for line in fdi.lines if "input in frame 'base_link'" in line]
    extra = [line for line in fdi.lines if "input carries position (6)" in line]
    assert len(frame) == 1 and len(extra) == 1


# ----------------------------------------------------------------------------- bag files
def test_a_metadata_number_where_a_string_belongs_is_named(ros_domain_id: int,
                                                          tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", [T0_NS + i * MS for i in range(50)])
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    doc["rosbag2_bagfile_information"]["topics_with_message_count"][0]["topic_metadata"][
        "type"] = 7
    meta.write_text(yaml.safe_dump(doc))
    proc = run_replay(bag, write_params(tmp_path / "p.yaml"))
    assert proc.returncode == 1
    assert proc.stderr.strip().endswith(
        "metadata.yaml: topics_with_message_count[0].topic_metadata.type is 7, where a "
        "string belongs")


def test_a_bag_cut_inside_its_summary_says_so(ros_domain_id: int, tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", [T0_NS + i * MS for i in range(500)])
    [f] = bag.glob("*.mcap")
    data = f.read_bytes()
    f.write_bytes(data[:-40])  # into the footer: every message is there
    proc = run_replay(bag, write_params(tmp_path / "p.yaml"))
    assert proc.returncode == 3
    assert "summary (index and statistics) is cut short" in proc.stderr
    assert "the 500 messages of /imu_array/rates are all there" in proc.stderr
    assert "()" not in proc.stderr
