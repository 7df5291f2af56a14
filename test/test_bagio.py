"""Bag I/O: round trips, interoperability with rosbags and mcap, real bags, failure modes."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from skewed_imu_fdi.io import bags as bagio
from skewed_imu_fdi.io.bags import BagError, BagWriter
from skewed_imu_fdi.io.durable_bag import recover_bag

T0 = 1_700_000_000_123_456_789
IDS = ["gyro_1", "gyro_2", "gyro_3", "gyro_4", "gyro_5", "gyro_6"]


def write_sample_bag(path: Path, epochs: int = 5, seed: int = 7) -> dict:
    """A bag with the three message types this package writes; returns what went in."""
    rng = np.random.default_rng(seed)
    rates = rng.normal(0.0, 0.3, size=(epochs, len(IDS)))
    body = rng.normal(0.0, 0.3, size=(epochs, 3))
    cov = np.diag([1e-6, 2e-6, 3e-6]).ravel()
    stamps = [T0 + k * 5_000_000 for k in range(epochs)]
    with BagWriter(path) as bag:
        bag.add_topic("imu_array/rates", bagio.JOINT_STATE_TYPE)
        bag.add_topic("fdi/imu", bagio.IMU_TYPE)
        bag.add_topic("/diagnostics", bagio.DIAGNOSTIC_ARRAY_TYPE)
        for k, stamp in enumerate(stamps):
            bag.write(
                "imu_array/rates", stamp, bagio.joint_state(stamp, "imu_array", IDS, rates[k])
            )
            bag.write("fdi/imu", stamp, bagio.imu(stamp, "imu_array", body[k], cov))
            statuses = [
                (2, "skewed_imu_fdi: gyro_5", "isolated", "gyro_5", [("state", "isolated")]),
                (0, "skewed_imu_fdi: array", "ok", "imu_array", [("healthy", "5"), ("k", str(k))]),
            ]
            bag.write("/diagnostics", stamp, bagio.diagnostic_array(stamp, statuses))
    return {"rates": rates, "body": body, "cov": cov, "stamps": stamps}


@pytest.fixture
def sample_bag(tmp_path: Path) -> tuple[Path, dict]:
    path = tmp_path / "sample"
    return path, write_sample_bag(path)


def assert_one_line_bag_error(excinfo: pytest.ExceptionInfo[BagError]) -> str:
    text = str(excinfo.value)
    assert text and "\n" not in text
    return text


# ---------------------------------------------------------------------------------------------
# Round trip and interoperability
# ---------------------------------------------------------------------------------------------


def test_round_trip_values_exact(sample_bag: tuple[Path, dict]) -> None:
    path, sent = sample_bag
    got = list(bagio.read_rates(path))
    assert [m.stamp_ns for m in got] == sent["stamps"]
    assert [m.log_time_ns for m in got] == sent["stamps"]
    for k, msg in enumerate(got):
        assert msg.frame_id == "imu_array"
        assert msg.names == IDS
        assert msg.velocities.dtype == np.float64
        np.testing.assert_array_equal(msg.velocities, sent["rates"][k])

    imus = [m for _, _, m in bagio.read_messages(path, ["fdi/imu"])]
    assert len(imus) == len(sent["stamps"])
    for k, msg in enumerate(imus):
        assert bagio.stamp_to_ns(msg.header.stamp) == sent["stamps"][k]
        w = msg.angular_velocity
        assert [w.x, w.y, w.z] == list(sent["body"][k])
        np.testing.assert_array_equal(msg.angular_velocity_covariance, sent["cov"])
        assert msg.orientation_covariance[0] == -1.0
        assert msg.linear_acceleration_covariance[0] == -1.0

    diags = list(bagio.read_messages(path, "/diagnostics"))
    assert len(diags) == len(sent["stamps"])
    topic, log_ns, arr = diags[-1]
    assert topic == "/diagnostics" and log_ns == sent["stamps"][-1]
    assert [s.level for s in arr.status] == [2, 0]
    assert arr.status[0].hardware_id == "gyro_5"
    assert arr.status[0].message == "isolated"
    assert [(v.key, v.value) for v in arr.status[1].values] == [("healthy", "5"), ("k", "4")]


def test_topics_counts_and_slash_insensitive(sample_bag: tuple[Path, dict]) -> None:
    path, sent = sample_bag
    assert bagio.list_topics(path) == {
        "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
        "/fdi/imu": "sensor_msgs/msg/Imu",
        "/imu_array/rates": "sensor_msgs/msg/JointState",
    }
    n = len(sent["stamps"])
    assert bagio.count_messages(path, "imu_array/rates") == n
    assert bagio.count_messages(path, "/imu_array/rates") == n
    assert len(list(bagio.read_rates(path, "/imu_array/rates"))) == n
    assert len(list(bagio.read_messages(path))) == 3 * n


def test_written_bag_is_rosbag2_v9_mcap(sample_bag: tuple[Path, dict]) -> None:
    path, sent = sample_bag
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["sample.mcap"]
    assert meta["message_count"] == 3 * len(sent["stamps"])
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"] for t in meta["topics_with_message_count"]
    }
    profile = qos["/imu_array/rates"]["offered_qos_profiles"][0]
    assert profile["reliability"] == "reliable" and profile["durability"] == "volatile"

    with AnyReader([path]) as reader:
        assert set(reader.topics) == {"/imu_array/rates", "/fdi/imu", "/diagnostics"}
        conns = [c for c in reader.connections if c.topic == "/imu_array/rates"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    assert len(msgs) == len(sent["stamps"])
    np.testing.assert_array_equal(msgs[0].velocity, sent["rates"][0])

    with (path / "sample.mcap").open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        counts: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert message.log_time >= T0
    assert counts == {t: len(sent["stamps"]) for t in qos}


def test_bare_mcap_file(sample_bag: tuple[Path, dict], tmp_path: Path) -> None:
    path, sent = sample_bag
    bare = tmp_path / "alone" / "run.mcap"
    bare.parent.mkdir()
    shutil.copy(path / "sample.mcap", bare)
    got = list(bagio.read_rates(bare))
    assert [m.stamp_ns for m in got] == sent["stamps"]
    np.testing.assert_array_equal(got[-1].velocities, sent["rates"][-1])
    assert bagio.count_messages(bare, "fdi/imu") == len(sent["stamps"])


def test_header_stamp_zero_falls_back_to_log_time(tmp_path: Path) -> None:
    path = tmp_path / "imu"
    with BagWriter(path) as bag:
        bag.add_topic("imu/data", bagio.IMU_TYPE)
        bag.write("imu/data", 5_000_000_000, bagio.imu(0, "base", [1, 2, 3], np.zeros(9)))
        bag.write(
            "imu/data", 6_000_000_000, bagio.imu(7_500_000_000, "base", [4, 5, 6], np.zeros(9))
        )
    times, rates = bagio.read_imu_angular_velocity(path)
    np.testing.assert_array_equal(times, [5.0, 7.5])
    np.testing.assert_array_equal(rates, [[1, 2, 3], [4, 5, 6]])


# ---------------------------------------------------------------------------------------------
# Writer safety
# ---------------------------------------------------------------------------------------------


def test_overwrite_refused_then_allowed(sample_bag: tuple[Path, dict]) -> None:
    path, _ = sample_bag
    with pytest.raises(BagError) as excinfo:
        BagWriter(path)
    assert "exists" in assert_one_line_bag_error(excinfo)
    assert bagio.count_messages(path, "imu_array/rates") == 5

    write_sample_bag_over(path)
    assert bagio.count_messages(path, "imu_array/rates") == 2
    assert sorted(p.name for p in path.parent.iterdir()) == ["sample"]


def write_sample_bag_over(path: Path) -> None:
    with BagWriter(path, overwrite=True) as bag:
        bag.add_topic("imu_array/rates", bagio.JOINT_STATE_TYPE)
        for k in range(2):
            bag.write("imu_array/rates", T0 + k, bagio.joint_state(T0 + k, "imu_array", ["a"], [k]))


def test_exception_inside_with_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "broken"
    with pytest.raises(RuntimeError, match="boom"), BagWriter(path) as bag:
        bag.add_topic("imu_array/rates", bagio.JOINT_STATE_TYPE)
        bag.write("imu_array/rates", T0, bagio.joint_state(T0, "imu_array", ["a"], [1.0]))
        assert any(p.name.startswith(".broken.partial-") for p in tmp_path.iterdir())
        assert not path.exists()
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_failed_overwrite_keeps_old_bag(sample_bag: tuple[Path, dict]) -> None:
    path, _ = sample_bag
    with pytest.raises(RuntimeError), BagWriter(path, overwrite=True) as bag:
        bag.add_topic("imu_array/rates", bagio.JOINT_STATE_TYPE)
        raise RuntimeError("stop")
    assert bagio.count_messages(path, "imu_array/rates") == 5
    assert sorted(p.name for p in path.parent.iterdir()) == ["sample"]


def test_writer_rejects_misuse(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic("x", bagio.JOINT_STATE_TYPE)
        with pytest.raises(BagError):
            bag.add_topic("/x", bagio.JOINT_STATE_TYPE)
        with pytest.raises(BagError):
            bag.add_topic("y", "no_such/msg/Type")
        with pytest.raises(BagError):
            bag.write("not_added", T0, bagio.joint_state(T0, "f", [], []))
        with pytest.raises(BagError):
            bag.write("x", T0, bagio.imu(T0, "f", [0, 0, 0], np.zeros(9)))
    with pytest.raises(BagError):
        bagio.joint_state(T0, "f", ["a", "b"], [1.0])
    with pytest.raises(BagError):
        bagio.diagnostic_array(T0, [(256, "n", "m", "h", [])])


def test_custom_qos_string(tmp_path: Path) -> None:
    qos = (
        "- history: 1\n  depth: 10\n  reliability: 2\n  durability: 2\n"
        "  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n"
        "  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false"
    )
    path = tmp_path / "qos"
    with BagWriter(path) as bag:
        bag.add_topic("fast", bagio.JOINT_STATE_TYPE, qos=qos)
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    profile = meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"][0]
    assert profile["reliability"] == "best_effort" and profile["depth"] == 10


# ---------------------------------------------------------------------------------------------
# Bags recorded by other tools (shared/real_bags)
# ---------------------------------------------------------------------------------------------


def test_talker_bag_has_no_rates_topic(real_bags: Path) -> None:
    talker = real_bags / "rosbag2_mcap" / "talker"
    with pytest.raises(BagError) as excinfo:
        list(bagio.read_rates(talker))
    text = assert_one_line_bag_error(excinfo)
    assert "/imu_array/rates" in text and "/topic" in text


def test_talker_bag_messages_are_read(real_bags: Path) -> None:
    # Its metadata.yaml (v4) and MCAP channels disagree on QoS; the messages must still come.
    talker = real_bags / "rosbag2_mcap" / "talker"
    for path in (talker, talker / "talker.mcap"):
        data = [m.data for _, _, m in bagio.read_messages(path, "topic")]
        assert data == [f"Hello, world! {k}" for k in range(10)]
    with pytest.raises(BagError) as excinfo:
        list(bagio.read_rates(talker, "topic"))
    assert "std_msgs/msg/String" in assert_one_line_bag_error(excinfo)


def test_ros1_imu_bag(real_bags: Path) -> None:
    times, rates = bagio.read_imu_angular_velocity(
        real_bags / "ros1_imu" / "sparkfun_razor.bag"
    )
    assert times.dtype == np.float64 and rates.shape == (2144, 3)
    assert times.shape == (2144,)
    assert 30.0 < times[-1] - times[0] < 32.0
    assert np.all(np.isfinite(rates)) and np.all(np.isfinite(times))
    assert 1.0 < np.abs(rates).max() < 100.0


def test_service_event_bag_can_be_listed(real_bags: Path) -> None:
    path = real_bags / "rosbag2_mcap" / "bag_with_topics_and_service_events"
    topics = bagio.list_topics(path)
    assert topics["/test_topic1"] == "test_msgs/msg/Strings"
    assert topics["/test_service1/_service_event"] == "test_msgs/srv/BasicTypes_Event"
    ((topic, _, msg),) = list(bagio.read_messages(path, "test_topic1"))
    assert topic == "/test_topic1" and msg.string_value_default1 == "Hello world!"
    with pytest.raises(BagError) as excinfo:
        list(bagio.read_rates(path))
    assert "/test_topic2" in assert_one_line_bag_error(excinfo)
    with pytest.raises(BagError) as excinfo:
        bagio.read_imu_angular_velocity(path)
    assert "none" in assert_one_line_bag_error(excinfo)


# ---------------------------------------------------------------------------------------------
# Unreadable input: always a one-line BagError
# ---------------------------------------------------------------------------------------------


def test_missing_and_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(BagError) as excinfo:
        list(bagio.read_rates(tmp_path / "nope"))
    assert "not found" in assert_one_line_bag_error(excinfo)
    (tmp_path / "folder").mkdir()
    with pytest.raises(BagError) as excinfo:
        bagio.list_topics(tmp_path / "folder")
    assert "metadata.yaml" in assert_one_line_bag_error(excinfo)
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError) as excinfo:
        bagio.list_topics(tmp_path / "notes.txt")
    assert "not a bag" in assert_one_line_bag_error(excinfo)


@pytest.mark.parametrize("suffix", [".mcap", ".bag", ".db3"])
def test_random_bytes_file(tmp_path: Path, suffix: str) -> None:
    rng = np.random.default_rng(1234)
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(rng.integers(0, 256, size=4096, dtype=np.uint8).tobytes())
    with pytest.raises(BagError) as excinfo:
        list(bagio.read_rates(path))
    assert_one_line_bag_error(excinfo)


def test_empty_mcap_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    path.write_bytes(b"")
    with pytest.raises(BagError):
        bagio.list_topics(path)


def test_corrupt_folder_bags(sample_bag: tuple[Path, dict], tmp_path: Path) -> None:
    path, _ = sample_bag
    rng = np.random.default_rng(99)
    bad_storage = tmp_path / "bad_storage"
    shutil.copytree(path, bad_storage)
    (bad_storage / "sample.mcap").write_bytes(rng.integers(0, 256, 2048, np.uint8).tobytes())
    bad_meta = tmp_path / "bad_meta"
    shutil.copytree(path, bad_meta)
    (bad_meta / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2\n")
    lost_file = tmp_path / "lost_file"
    shutil.copytree(path, lost_file)
    (lost_file / "sample.mcap").unlink()
    for bad in (bad_storage, bad_meta, lost_file):
        with pytest.raises(BagError) as excinfo:
            list(bagio.read_rates(bad))
        assert_one_line_bag_error(excinfo)


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.95])
def test_truncated_mcap(sample_bag: tuple[Path, dict], tmp_path: Path, keep: float) -> None:
    path, _ = sample_bag
    data = (path / "sample.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(BagError) as excinfo:
        list(bagio.read_rates(cut))
    assert_one_line_bag_error(excinfo)


def _rewrite_with_mcap(src: Path, out: Path, **options: object) -> None:
    """The messages of the MCAP file ``src`` written again by the mcap library's writer (another
    writer's layout: messages outside chunks, or compressed chunks)."""
    from mcap.writer import Writer

    with src.open("rb") as f, out.open("wb") as g:
        writer = Writer(g, **options)  # type: ignore[arg-type]
        writer.start(profile="ros2", library="test")
        ids: dict[tuple[str, int], int] = {}
        for schema, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            assert schema is not None
            if ("s", schema.id) not in ids:
                ids["s", schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                             schema.data)
            if ("c", channel.id) not in ids:
                ids["c", channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, ids["s", schema.id],
                    channel.metadata)
            writer.add_message(ids["c", channel.id], msg.log_time, msg.data, msg.publish_time)
        writer.finish()


def _rates_per_record(data: bytes) -> list[tuple[int, int]]:
    """(end offset, rates messages in it) of each top-level record of a complete MCAP file."""
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    f = io.BytesIO(data)
    out, rates = [], set()
    for record in StreamReader(f, emit_chunks=True).records:
        inner = breakup_chunk(record) if isinstance(record, Chunk) else [record]
        rates |= {r.id for r in inner
                  if isinstance(r, Channel) and r.topic == "/imu_array/rates"}
        out.append((f.tell(), sum(isinstance(r, Message) and r.channel_id in rates
                                  for r in inner)))
    return out


@pytest.mark.parametrize("layout", [{"use_chunking": False},
                                    {"compression": "zstd", "chunk_size": 1500},
                                    {"compression": "lz4", "chunk_size": 2500}])
def test_a_truncated_mcap_of_another_writer_keeps_the_messages_of_its_complete_records(
    tmp_path: Path, layout: dict
) -> None:
    """Cut anywhere, a file of messages outside chunks keeps every message before the cut; one
    of compressed chunks the messages of its complete chunks (a compressed chunk cut short
    cannot be read), each whole and in order."""
    from mcap.writer import CompressionType

    src = tmp_path / "sample"
    sent = write_sample_bag(src, epochs=40)
    if "compression" in layout:
        layout = {**layout, "compression": CompressionType[layout["compression"].upper()]}
    full = tmp_path / "full.mcap"
    _rewrite_with_mcap(src / "sample.mcap", full, **layout)
    data = full.read_bytes()
    records = _rates_per_record(data)
    assert sum(n for _end, n in records) == 40 and sum(n > 0 for _e, n in records) > 3
    starts = [8] + [end for end, _n in records[:-1]]
    cuts = sorted({c for s, (e, _n) in zip(starts, records, strict=True)
                   for c in (s, s + 1, s + 9, (s + e) // 2, e - 1)})
    cut = tmp_path / "cut.mcap"
    for at in cuts:
        cut.write_bytes(data[:at])
        want = sum(n for end, n in records if end <= at)
        got = []
        with pytest.raises(BagError) as excinfo:
            got.extend(bagio.read_rates(cut))
        assert len(got) == want, at
        if got:
            np.testing.assert_array_equal(np.stack([m.velocities for m in got]),
                                          sent["rates"][:want])
            assert [m.stamp_ns for m in got] == sent["stamps"][:want]
        if isinstance(excinfo.value, bagio.BagTruncated):
            assert excinfo.value.messages == want
        else:  # before the rates topic was declared
            assert want == 0 and "not in bag" in assert_one_line_bag_error(excinfo), at


def test_a_real_zstd_chunk_is_read_whole_or_not_at_all(real_bags: Path, tmp_path: Path) -> None:
    """The talker bag (bags/real/PROVENANCE.md: MCAP by the mcap Go tool, one zstd chunk),
    cut inside its chunk and just after it."""
    [src] = (real_bags / "rosbag2_mcap" / "talker").glob("*.mcap")
    data = src.read_bytes()
    with src.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    [chunk] = summary.chunk_indexes
    assert chunk.compression == "zstd"
    end = chunk.chunk_start_offset + chunk.chunk_length
    cut = tmp_path / "talker.mcap"
    for at, want in ((end - 1, []), (end, [f"Hello, world! {k}" for k in range(10)])):
        cut.write_bytes(data[:at])
        with pytest.raises(BagError) as excinfo:
            list(bagio.read_rates(cut, "topic"))
        text = assert_one_line_bag_error(excinfo)
        if want:
            assert "std_msgs/msg/String" in text  # the topic was read, it is not JointState
        else:
            assert "topics before the break: none" in text
        recovered = tmp_path / f"recovered_{at}.mcap"
        recovered.write_bytes(data[:at])
        assert recover_bag(recovered).messages == ({"/topic": 10, "/rosout": 10} if want else {})
        if want:
            assert [m.data for _t, _n, m in bagio.read_messages(recovered, "topic")] == want
        else:
            assert bagio.list_topics(recovered) == {}


def test_imu_topic_choice(sample_bag: tuple[Path, dict], tmp_path: Path) -> None:
    path, sent = sample_bag
    times, rates = bagio.read_imu_angular_velocity(path)  # the single Imu topic: /fdi/imu
    np.testing.assert_array_equal(rates, sent["body"])
    np.testing.assert_array_equal(times, np.array(sent["stamps"]) / 1e9)
    two = tmp_path / "two_imus"
    with BagWriter(two) as bag:
        bag.add_topic("a/imu", bagio.IMU_TYPE)
        bag.add_topic("b/imu", bagio.IMU_TYPE)
    with pytest.raises(BagError) as excinfo:
        bagio.read_imu_angular_velocity(two)
    assert "/a/imu" in assert_one_line_bag_error(excinfo)
    times, rates = bagio.read_imu_angular_velocity(two, "a/imu")
    assert times.shape == (0,) and rates.shape == (0, 3)
    with pytest.raises(BagError) as excinfo:
        bagio.read_imu_angular_velocity(path, "imu_array/rates")
    assert "expected sensor_msgs/msg/Imu" in assert_one_line_bag_error(excinfo)
