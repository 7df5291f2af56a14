"""The installed executables as processes (the path `ros2 run` uses), over real DDS in the
test's own domain: a live run recorded and replayed, record's shutdown, bad parameters."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import SCENARIOS, Observer, isolated_context, spin_until
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import Imu, JointState

from skewed_imu_fdi.cli.simulate import load_scenario
from skewed_imu_fdi.io.bags import read_messages
from skewed_imu_fdi.io.durable_bag import METADATA_TMP, DurableBagWriter
from skewed_imu_fdi.nodes.record import (
    DEFAULT_TOPICS,
    Recorder,
    matches,
    offered_qos_yaml,
    subscription_qos,
)
from skewed_imu_fdi.nodes.specs import EXECUTORS
from skewed_imu_fdi.tools.live_demo import Child, executable, ros_env, run_live, summarize

DOUBLE_FAULT = SCENARIOS / "double_fault_dodecahedron6.yaml"
GEOMETRY = yaml.safe_load(DOUBLE_FAULT.read_text())["/**"]["ros__parameters"]


def mcap_counts(bag: Path) -> dict[str, int]:
    """Messages per topic, read with the mcap library (which needs a properly closed file)."""
    [path] = bag.glob("*.mcap")
    counts: dict[str, int] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, "no summary: the bag was not closed"
        for _schema, channel, _msg in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def rosbags_counts(bag: Path) -> dict[str, int]:
    with Reader(bag) as r:
        return {c.topic: c.msgcount for c in r.connections}


def raw_messages(bag: Path, topic: str) -> list[bytes]:
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == topic]
        return [bytes(raw) for _c, _t, raw in r.messages(connections=conns)]


def test_live_run_is_recorded_and_replays_to_the_same_events(
    ros_domain_id: int, tmp_path: Path
) -> None:
    run = run_live(DOUBLE_FAULT, tmp_path / "live", echo=None)
    n = 800
    assert run.published == n and run.processed == n
    live = run.events
    assert live["samples"] == n and live["received"] == n and live["rejected"] == {}
    assert live["excluded"] == ["gyro_1", "gyro_4"]
    assert [e["kind"] for e in live["events"]] == ["detected", "isolated"]
    latency = live["latency"]["stamp_to_publish"]
    assert latency["count"] == live["published_rates"] > 0.9 * n and latency["ahead"] == 0

    # the bag opens with rosbags and with mcap, with every epoch and the publishers' QoS
    counts = rosbags_counts(run.bag)
    assert counts == mcap_counts(run.bag)
    assert counts["/imu_array/rates"] == n and counts["/sim/truth"] == n
    # every fdi/imu from the first: record was matched to fdi_node before the run began
    assert counts["/fdi/imu"] == live["published_rates"] > 0.9 * n
    assert counts["/diagnostics"] > 0 and counts["/sim/faults"]
    assert counts["/fdi/statistics"] > 0
    meta = yaml.safe_load((run.bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in meta["topics_with_message_count"]}
    assert qos["/imu_array/rates"][0]["reliability"] == "reliable"
    assert qos["/fdi/imu"][0]["durability"] == "volatile"

    # replay (the installed executable) of the recorded bag, epoch by epoch as the node
    # processes it (replay's blocks give the same to rounding: test_golden, test_block):
    # the live run's events
    events = tmp_path / "replay.json"
    out = tmp_path / "replayed"
    proc = subprocess.run(
        [str(executable("replay")), str(run.bag), "--params-file", str(DOUBLE_FAULT),
         "--events", str(events), "--output", str(out), "--per-epoch", "-q"],
        env=ros_env(), capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    offline = json.loads(events.read_text())
    assert offline["samples"] == live["samples"]
    assert offline["excluded"] == live["excluded"]
    assert offline["events"] == live["events"]
    # ... and the same messages, byte for byte (up to the zeros DDS pads a message with to a
    # multiple of 4): every rate and test statistic, and every diagnostics message of the
    # stamp schedule (live adds wall-clock ones while its input is silent) but its stamp,
    # the node's clock live (as diagnostic_updater stamps), the bag's time in replay
    def wire(bag: Path, topic: str) -> list[bytes]:
        return [b + b"\0" * (-len(b) % 4) for b in raw_messages(bag, topic)]

    def unstamped(msgs: list[bytes]) -> set[bytes]:
        return {m[:4] + m[12:] for m in msgs}  # CDR header, then header.stamp (8 bytes)

    assert wire(out, "/fdi/imu") == wire(run.bag, "/fdi/imu")
    assert wire(out, "/fdi/statistics") == wire(run.bag, "/fdi/statistics")
    assert unstamped(wire(out, "/diagnostics")) <= unstamped(wire(run.bag, "/diagnostics"))
    # by default (latency_status false) every /diagnostics array is the FDI's own: one
    # status per sensor and the array's summary
    names = [sorted(st.name for st in msg.status)
             for _t, _l, msg in read_messages(run.bag, ["/diagnostics"])]
    expected = sorted([f"fdi_node: {sid}" for sid in GEOMETRY["sensor_ids"]]
                      + ["fdi_node: array"])
    assert names and all(n == expected for n in names)

    s = summarize(run)
    assert s.replay_same and s.recorded == n
    assert s.rate is not None and 2.5 < s.rate.mean_d2 < 3.5


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_record_closes_the_bag_on_a_signal(
    ros_domain_id: int, tmp_path: Path, sig: signal.Signals
) -> None:
    bag = tmp_path / "bag"
    sent = 50
    with isolated_context(ros_domain_id) as ctx:
        node = Node("test_talker", context=ctx)
        pub = node.create_publisher(Imu, "test/imu", QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        rec = Child("record", [str(executable("record")), str(bag), "--topics", "test/imu"],
                    ros_env(), None)
        try:
            rec.wait_for("recording /test/imu ", 30.0)
            spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20.0, "record")
            for _ in range(sent):
                pub.publish(Imu())
            # reliable: once acknowledged, record has every message
            assert pub.wait_for_all_acked(Duration(seconds=20.0))
            rec.proc.send_signal(sig)
            assert rec.wait(20.0) == 0, rec.tail()
        finally:
            if rec.proc.poll() is None:
                rec.stop()
            node.destroy_node()
            executor.shutdown()
    assert f"wrote {sent} messages" in rec.tail(1)
    counts = rosbags_counts(bag)
    assert counts == mcap_counts(bag) == {"/test/imu": sent}
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    [topic] = meta["topics_with_message_count"]
    [offered] = topic["topic_metadata"]["offered_qos_profiles"]
    assert offered["reliability"] == "reliable" and offered["durability"] == "transient_local"


RATES_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def epoch(i: int) -> JointState:
    """Epoch i of a healthy array turning at 0.1 rad/s, stamped 1 ms apart."""
    msg = JointState()
    ns = 1_700_000_000 * 10**9 + i * 1_000_000
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
    msg.header.frame_id = "imu_array"
    msg.name = list(GEOMETRY["sensor_ids"])
    axes = np.reshape(GEOMETRY["sensor_axes"], (-1, 3))
    msg.velocity = (axes @ [0.1, 0.0, 0.0] + 1e-9 * (i % 13)).tolist()
    return msg


def published_prefix(bag: Path) -> int:
    """How many messages the (complete) bag holds, checked to be epochs 0..k-1 in order."""
    stamps = [m.header.stamp for _t, _l, m in read_messages(bag, "imu_array/rates")]
    want = [epoch(i).header.stamp for i in range(len(stamps))]
    assert [(t.sec, t.nanosec) for t in stamps] == [(t.sec, t.nanosec) for t in want]
    return len(stamps)


def flushed_count(bag: Path) -> int:
    try:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())
        return int(meta["rosbag2_bagfile_information"]["message_count"])
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return -1


def test_record_takes_what_its_subscriptions_had_received_when_it_stops(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """Why record stops on its own signal handlers: messages DDS has received (and
    acknowledged to a reliable publisher) wait in the reader's queue until a callback takes
    them. Here none is taken before the stop; the drain then takes all 50, where shutting
    the context down at once (rclpy's handler) would have lost them."""
    with isolated_context(ros_domain_id) as ctx:
        node = Node("test_talker", context=ctx)
        pub = node.create_publisher(Imu, "test/imu", QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE))
        executor, talker = SingleThreadedExecutor(context=ctx), SingleThreadedExecutor(context=ctx)
        talker.add_node(node)
        with DurableBagWriter(tmp_path / "bag") as bag:
            rec = Recorder(bag, ["test/imu"], context=ctx)
            executor.add_node(rec)
            try:
                spin_until(executor, lambda: "/test/imu" in rec.counts, 20.0, "the subscription")
                spin_until(talker, lambda: pub.get_subscription_count() >= 1, 20.0, "record")
                for _ in range(50):
                    pub.publish(Imu())
                assert pub.wait_for_all_acked(Duration(seconds=20.0))
                assert rec.counts["/test/imu"] == 0  # nothing taken yet
                rec.drain()
                assert rec.counts["/test/imu"] == 50
            finally:
                rec.destroy_node()
                node.destroy_node()
                executor.shutdown()
                talker.shutdown()
    assert rosbags_counts(tmp_path / "bag") == {"/test/imu": 50}


def _offered(bag: Path) -> dict[str, list[dict[str, object]]]:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
            for t in meta["topics_with_message_count"]}


@pytest.mark.parametrize("reliability", [ReliabilityPolicy.RELIABLE,
                                         ReliabilityPolicy.BEST_EFFORT])
def test_record_subscribes_to_the_package_topics_before_any_publisher(
    ros_domain_id: int, tmp_path: Path, reliability: ReliabilityPolicy
) -> None:
    """A publisher that comes after record finds its subscription there: the first epoch
    sent once they match is in the bag. A best-effort publisher (a driver's) is matched by
    subscribing again; the offered QoS in metadata.yaml is the publisher's."""
    sent = 200
    with isolated_context(ros_domain_id) as ctx:
        node = Node("test_array", context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        with DurableBagWriter(tmp_path / "bag") as bag:
            rec = Recorder(bag, DEFAULT_TOPICS, context=ctx)
            executor.add_node(rec)
            try:
                # subscribed at once, to every topic of the package, before any publisher
                assert set(rec.counts) == {"/" + t.lstrip("/") for t in DEFAULT_TOPICS}
                assert node.get_publishers_info_by_topic("/imu_array/rates") == []
                pub = node.create_publisher(JointState, "imu_array/rates", QoSProfile(
                    depth=1000, reliability=reliability))
                if reliability == ReliabilityPolicy.BEST_EFFORT:  # record subscribes again
                    spin_until(executor, lambda: rec.get_subscriptions_info_by_topic(
                        "/imu_array/rates")[0].qos_profile.reliability == reliability, 20.0,
                        "record's best-effort subscription")
                spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20.0, "record")
                for i in range(sent):
                    pub.publish(epoch(i))
                spin_until(executor, lambda: rec.counts["/imu_array/rates"] >= sent, 20.0,
                           f"{sent} epochs in the bag")
            finally:
                rec.destroy_node()
                node.destroy_node()
                executor.shutdown()
    assert published_prefix(tmp_path / "bag") == sent  # epochs 0.. in order
    assert rosbags_counts(tmp_path / "bag") == {"/imu_array/rates": sent}
    [offered] = _offered(tmp_path / "bag")["/imu_array/rates"]
    assert offered["reliability"] == reliability.name.lower()


def test_record_takes_another_type_on_a_package_topic_as_published(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """An Imu published on imu_array/rates (not the package's JointState) is recorded as
    what it is, once its publisher is discovered."""
    # two contexts: one DDS participant takes one type per topic name
    with isolated_context(ros_domain_id) as ctx, isolated_context(ros_domain_id) as other:
        node = Node("test_imu", context=other)
        executor = SingleThreadedExecutor(context=ctx)
        with DurableBagWriter(tmp_path / "bag") as bag:
            rec = Recorder(bag, ["imu_array/rates"], context=ctx)
            executor.add_node(rec)
            pub = node.create_publisher(Imu, "imu_array/rates", 10)
            try:
                spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20.0, "record")
                pub.publish(Imu())
                spin_until(executor, lambda: rec.counts["/imu_array/rates"] == 1, 20.0,
                           "the Imu in the bag")
            finally:
                rec.destroy_node()
                node.destroy_node()
                executor.shutdown()
    with Reader(tmp_path / "bag") as r:
        assert [(c.topic, c.msgtype, c.msgcount) for c in r.connections] == [
            ("/imu_array/rates", "sensor_msgs/msg/Imu", 1)]


def test_record_started_after_a_latched_fault_state_has_it(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """fdi/fault_state is latched: record, started after it was published, still has it."""
    with isolated_context(ros_domain_id) as ctx:
        node = Node("test_fdi", context=ctx)
        pub = node.create_publisher(DiagnosticArray, "fdi/fault_state", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        pub.publish(DiagnosticArray())
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        with DurableBagWriter(tmp_path / "bag") as bag:
            rec = Recorder(bag, ["fdi/fault_state"], context=ctx)
            executor.add_node(rec)
            try:
                spin_until(executor, lambda: rec.counts["/fdi/fault_state"] == 1, 20.0,
                           "the latched fault state")
            finally:
                rec.destroy_node()
                node.destroy_node()
                executor.shutdown()
    assert rosbags_counts(tmp_path / "bag") == {"/fdi/fault_state": 1}
    [offered] = _offered(tmp_path / "bag")["/fdi/fault_state"]
    assert offered["durability"] == "transient_local"


def test_record_killed_keeps_what_came_up_to_a_second_before_and_recover_completes_it(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """SIGKILL (as a power loss): the bag is at its path with every message acknowledged a
    second before; `replay` reads it (exit 3); `record --recover` makes it complete."""
    bag = tmp_path / "bag"
    first, second = 500, 300
    with isolated_context(ros_domain_id) as ctx:
        node = Node("test_array", context=ctx)
        pub = node.create_publisher(JointState, "imu_array/rates", RATES_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        rec = Child("record", [str(executable("record")), str(bag), "--topics",
                               "imu_array/rates"], ros_env(), None)
        try:
            rec.wait_for("recording /imu_array/rates ", 30.0)
            spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20.0, "record")
            for i in range(first):
                pub.publish(epoch(i))
            assert pub.wait_for_all_acked(Duration(seconds=20.0))
            acked = time.monotonic()
            spin_until(executor, lambda: flushed_count(bag) >= first, 10.0, "the flush")
            on_disk_after = time.monotonic() - acked
            for i in range(first, first + second):
                pub.publish(epoch(i))
            assert pub.wait_for_all_acked(Duration(seconds=20.0))
            rec.proc.send_signal(signal.SIGKILL)
            assert rec.wait(20.0) == -signal.SIGKILL
        finally:
            if rec.proc.poll() is None:
                rec.stop()
            node.destroy_node()
            executor.shutdown()
    assert on_disk_after < 1.0, f"acknowledged messages reached the disk after {on_disk_after} s"
    # the kill may land inside a flush, between metadata.yaml's temporary file and its rename
    left = {p.name for p in bag.iterdir()}
    assert {"bag.mcap", "metadata.yaml"} <= left <= {"bag.mcap", "metadata.yaml", METADATA_TMP}
    replay = subprocess.run(
        [str(executable("replay")), str(bag), "--params-file", str(DOUBLE_FAULT)],
        env=ros_env(), capture_output=True, text=True, timeout=120)
    assert replay.returncode == 3, replay.stderr
    replayed = int(replay.stdout.split()[0])
    assert first <= replayed <= first + second
    recover = subprocess.run([str(executable("record")), "--recover", str(bag)],
                             env=ros_env(), capture_output=True, text=True, timeout=120)
    assert recover.returncode == 0, recover.stderr
    assert recover.stderr.startswith(f"record: recovered {replayed} messages")
    assert published_prefix(bag) == replayed
    assert mcap_counts(bag) == rosbags_counts(bag) == {"/imu_array/rates": replayed}
    assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "metadata.yaml"]


def test_record_over_a_file_size_limit_stops_in_one_line_and_keeps_the_bag(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """A full disk, as a file-size limit (ulimit -f 200: 200 KiB): one line, exit 1, what was
    written kept, and `record --recover` completes it."""
    bag = tmp_path / "bag"
    cmd = f"ulimit -f 200 && exec {executable('record')} {bag} --topics imu_array/rates"
    sent = 0
    with isolated_context(ros_domain_id) as ctx:
        node = Node("test_array", context=ctx)
        pub = node.create_publisher(JointState, "imu_array/rates", RATES_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        rec = Child("record", ["bash", "-c", cmd], ros_env(), None)
        try:
            rec.wait_for("recording /imu_array/rates ", 30.0)
            spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20.0, "record")
            while rec.proc.poll() is None and sent < 20_000:  # about 3 MB: far over
                for _ in range(100):
                    pub.publish(epoch(sent))
                    sent += 1
                # paced by the acknowledgements (over UDP: shared memory fails under ulimit)
                pub.wait_for_all_acked(Duration(seconds=0.2))
            assert rec.wait(20.0) == 1, rec.tail()  # (every line read: the last is the error)
        finally:
            if rec.proc.poll() is None:
                rec.stop()
            node.destroy_node()
            executor.shutdown()
    last = rec.lines[-1]
    assert last.startswith(f"record: error: cannot write bag {bag}: File too large; the ")
    assert last.endswith(f"on disk are kept: `record --recover {bag}` completes the bag")
    kept = int(last.split("; the ")[1].split()[0])
    assert kept > 0
    recover = subprocess.run([str(executable("record")), "--recover", str(bag)],
                             env=ros_env(), capture_output=True, text=True, timeout=120)
    assert recover.returncode == 0, recover.stderr
    assert published_prefix(bag) == kept  # the count said is the count on disk


def _endpoint(reliability: ReliabilityPolicy, durability: DurabilityPolicy) -> object:
    return SimpleNamespace(qos_profile=QoSProfile(depth=10, reliability=reliability,
                                                  durability=durability))


def test_record_matches_every_publisher() -> None:
    reliable = _endpoint(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    best_effort = _endpoint(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    qos = subscription_qos([reliable])
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    qos = subscription_qos([reliable, best_effort])
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos.durability == DurabilityPolicy.VOLATILE
    assert matches(subscription_qos([reliable]), [reliable])
    assert not matches(subscription_qos([reliable]), [reliable, best_effort])
    assert matches(subscription_qos([reliable, best_effort]), [reliable, best_effort])
    profiles = yaml.safe_load(offered_qos_yaml([reliable, best_effort]))
    assert [p["reliability"] for p in profiles] == ["reliable", "best_effort"]
    assert profiles[1]["deadline"] == {"sec": 0, "nsec": 0}


def test_record_refuses_to_overwrite_and_stops_after_its_duration(
    ros_domain_id: int, tmp_path: Path
) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "keep").write_text("x")
    proc = subprocess.run([str(executable("record")), str(bag)], env=ros_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "refusing to overwrite" in proc.stderr and "--overwrite" in proc.stderr
    assert (bag / "keep").read_text() == "x"
    proc = subprocess.run(
        [str(executable("record")), str(bag), "--overwrite", "--duration", "0.5",
         "--topics", "nothing/here"],
        env=ros_env(), capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert not (bag / "keep").exists()
    assert rosbags_counts(bag) == {} and mcap_counts(bag) == {}


def write_params(path: Path, section: str = "/**", **values: object) -> Path:
    params = {**GEOMETRY, **values}
    params = {k: v for k, v in params.items() if v is not None}
    path.write_text(yaml.safe_dump({section: {"ros__parameters": params}}))
    return path


@pytest.mark.parametrize(
    ("node", "values", "message"),
    [
        ("fdi_node", {"noise_stddev": "abc"}, "parameter 'noise_stddev' must be a number"),
        ("fdi_node", {"window": 0}, "parameter 'window' is 0, must be >= 1"),
        ("fdi_node", {"false_alarm_probability": 0.9}, "must be <= 0.5"),
        ("fdi_node", {"sensor_axes": [1.0, 0.0, 0.0] * 3 + [0.0, 1.0, 0.0] * 3},
         "bad geometry: the sensor axes span fewer than 3 dimensions"),
        ("fdi_node", {"noise_stddev": None}, "parameter 'noise_stddev' is required"),
        ("fdi_node", {"executor": "multi_threaded"},
         "parameter 'executor' is 'multi_threaded', expected one of: events, single_threaded"),
        ("simulator_node", {"fault_sensors": ["gyro_9"], "fault_kinds": ["bias"],
                            "fault_starts": [1.0], "fault_magnitudes": [1e-6]},
         "fault on 'gyro_9', which is not in sensor_ids"),
        ("simulator_node", {"rate_hz": -5.0}, "parameter 'rate_hz' is -5.0, must be >= 0.1"),
    ],
)
def test_bad_parameter_file_exits_non_zero_with_one_line(
    ros_domain_id: int, tmp_path: Path, node: str, values: dict[str, object], message: str
) -> None:
    params = write_params(tmp_path / "bad.yaml", **values)
    proc = subprocess.run([str(executable(node)), "--ros-args", "--params-file", str(params)],
                          env=ros_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(f"{node}: error: ") and message in last, proc.stderr


def test_mixed_number_list_is_a_clear_error(ros_domain_id: int, tmp_path: Path) -> None:
    params = tmp_path / "mixed.yaml"
    params.write_text("/**:\n  ros__parameters:\n    sensor_axes: [1, 0.5, 0]\n")
    proc = subprocess.run(
        [str(executable("fdi_node")), "--ros-args", "--params-file", str(params)],
        env=ros_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("fdi_node: error: ") and "decimal point" in last


@pytest.mark.parametrize("kind", EXECUTORS)
def test_fdi_node_integer_doubles_and_sigterm_writes_events(
    ros_domain_id: int, tmp_path: Path, kind: str
) -> None:
    events = tmp_path / "events.json"
    params = write_params(tmp_path / "p.yaml", section="fdi_node", noise_stddev=1,
                          diagnostics_rate=5, events_file=str(events), executor=kind)
    fdi = Child("fdi_node", [str(executable("fdi_node")), "--ros-args", "--params-file",
                             str(params)], ros_env(), None)
    try:
        fdi.wait_for(f"listening on /imu_array/rates .*; executor {kind}\\)", 30.0)
        fdi.proc.send_signal(signal.SIGTERM)
        assert fdi.wait(20.0) == 0, fdi.tail()
    finally:
        if fdi.proc.poll() is None:
            fdi.stop()
    summary = json.loads(events.read_text())
    assert summary["samples"] == 0 and summary["events"] == []
    assert summary["sensor_ids"] == GEOMETRY["sensor_ids"]
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_simulator_node_moves_with_a_real_imu_bag(
    ros_domain_id: int, tmp_path: Path, real_bags: Path
) -> None:
    """motion 'recording': the truth is the real bag's angular velocity, found relative to
    the parameter file, exactly as simulate computes it."""
    bag = real_bags / "ros1_imu" / "sparkfun_razor.bag"
    params = write_params(tmp_path / "scenario.yaml", motion="recording", duration=1.0,
                          motion_bag=os.path.relpath(bag, tmp_path))
    expected = load_scenario(params)[0]
    assert expected.motion.recording is not None and expected.duration == 1.0
    truth = expected.run().truth
    with isolated_context(ros_domain_id) as ctx:
        observer = Observer(ctx)
        observer.create_subscription(JointState, "imu_array/rates", lambda m: None, 10)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(observer)
        sim = Child("simulator_node", [str(executable("simulator_node")), "--ros-args",
                                       "--params-file", str(params),
                                       "-p", "wait_for_subscribers:=1"], ros_env(), None)
        try:
            spin_until(executor, lambda: len(observer.truth) == len(truth), 60.0,
                       "the whole run on sim/truth")
            assert sim.wait(30.0) == 0, sim.tail()
        finally:
            if sim.proc.poll() is None:
                sim.stop()
            observer.destroy_node()
            executor.shutdown()
    got = np.array([observer.truth[s] for s in sorted(observer.truth)])
    np.testing.assert_array_equal(got, truth)
    assert np.ptp(truth, axis=0).max() > 0.1  # it really moves
