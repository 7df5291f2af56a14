"""durable_bag: a recording's bag survives a kill and a full disk, and `record --recover`
completes it (issue 11). Processes stand in for the recorder: they write and then die with
os._exit (no clean-up runs, as under SIGKILL), or hit a file-size limit."""

from __future__ import annotations

import resource
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from skewed_imu_fdi.io.bags import (
    JOINT_STATE_TYPE,
    RATES_TOPIC,
    TYPESTORE,
    BagError,
    BagTruncated,
    joint_state,
    read_rates,
    stamp_to_ns,
)
from skewed_imu_fdi.io.durable_bag import METADATA_TMP, DurableBagWriter, recover_bag
from skewed_imu_fdi.nodes import record

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "config" / "dodecahedron6.yaml"
_ARRAY = yaml.safe_load(PARAMS.read_text())["/**"]["ros__parameters"]
IDS = _ARRAY["sensor_ids"]
H = np.reshape(_ARRAY["sensor_axes"], (-1, 3))
T0 = 1_700_000_000 * 10**9


def message(i: int) -> bytes:
    """Epoch i of a healthy array turning at 0.1 rad/s (its noise seeded by i)."""
    noise = np.random.default_rng(i).normal(0.0, _ARRAY["noise_stddev"], len(IDS))
    m = joint_state(T0 + i * 1_000_000, "imu_array", IDS, H @ [0.1, 0.0, 0.02 * (i % 7)] + noise)
    return bytes(TYPESTORE.serialize_cdr(m, JOINT_STATE_TYPE))


WRITER = textwrap.dedent("""
    import os, sys
    from skewed_imu_fdi.io.durable_bag import DurableBagWriter
    from test_durable_bag import message
    path, flush_at, total = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    bag = DurableBagWriter(path).__enter__()
    bag.add_topic("imu_array/rates", "sensor_msgs/msg/JointState")
    for i in range(total):
        bag.write_raw("imu_array/rates", 1_700_000_000 * 10**9 + i * 1_000_000, message(i))
        if i + 1 == flush_at:
            bag.flush()
    print(bag.flushed, flush=True)
    os._exit(0)  # no close, no clean-up: what SIGKILL leaves
""")


def run_writer(path: Path, flush_at: int, total: int, fsize: int | None = None
               ) -> subprocess.CompletedProcess[str]:
    def limit() -> None:
        if fsize is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return subprocess.run([sys.executable, "-c", WRITER, str(path), str(flush_at), str(total)],
                          capture_output=True, text=True, timeout=120, preexec_fn=limit,
                          env={"PYTHONPATH": f"{REPO}:{REPO / 'test'}", "PATH": "/usr/bin"})


def raw_topic(bag: Path, topic: str = RATES_TOPIC) -> list[bytes]:
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == "/" + topic.lstrip("/")]
        return [bytes(raw) for _c, _t, raw in r.messages(connections=conns)]


def mcap_count(bag: Path) -> int:
    [f] = bag.glob("*.mcap")
    with f.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n = sum(1 for _ in reader.iter_messages())
        assert n == summary.statistics.message_count
        return n


def test_the_rosbags_internals_the_flush_relies_on_are_there(tmp_path: Path) -> None:
    with DurableBagWriter(tmp_path / "bag") as bag:
        storage = bag._open_writer().storage
        assert hasattr(storage.chunk, "bio") and callable(storage.close_chunk)
        assert storage.bio.writable()


def test_a_killed_writer_leaves_a_bag_at_its_path_that_replay_reads_and_recover_completes(
    tmp_path: Path,
) -> None:
    bag = tmp_path / "bag"
    proc = run_writer(bag, flush_at=3000, total=3500)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) == 3000
    assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "metadata.yaml"]
    assert not list(tmp_path.glob(".*")), "nothing hidden: the bag is at its path"
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == 3000
    with pytest.raises(BagTruncated) as info:
        got = [m.velocities for m in read_rates(bag)]
    assert info.value.messages == 3000 and "without its summary" in str(info.value)
    replay = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.cli.replay", str(bag), "--params-file",
         str(PARAMS)], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert replay.returncode == 3, replay.stderr
    assert replay.stdout.startswith("3000 epochs") and "no fault detected" in replay.stdout

    result = recover_bag(bag)
    assert result.recovered and result.messages == {"/imu_array/rates": 3000}
    assert raw_topic(bag) == [message(i) for i in range(3000)]
    assert mcap_count(bag) == 3000
    with AnyReader([bag]) as r:
        [conn] = r.connections
        assert conn.msgtype == JOINT_STATE_TYPE and conn.digest == TYPESTORE.hash_rihs01(
            JOINT_STATE_TYPE)
        got = [stamp_to_ns(r.deserialize(raw, conn.msgtype).header.stamp) for _c, _t, raw
               in r.messages()]
    assert got == [T0 + i * 1_000_000 for i in range(3000)]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == 3000
    before = (bag / "bag.mcap").read_bytes()
    assert not recover_bag(bag).recovered  # complete now: left alone
    assert (bag / "bag.mcap").read_bytes() == before
    assert not list(tmp_path.glob(".*"))


def test_a_cut_anywhere_recovers_a_prefix_of_what_was_written(tmp_path: Path) -> None:
    """However the file ends (a cut in a chunk, in a record header, in the summary), the
    recovered bag is the first k messages, k at least those of the chunks before the cut."""
    full = tmp_path / "full"
    with DurableBagWriter(full) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        for i in range(2000):
            bag.write_raw(RATES_TOPIC, T0 + i * 1_000_000, message(i))
            if i % 250 == 249:
                bag.flush()
    data = (full / "full.mcap").read_bytes()
    sent = [message(i) for i in range(2000)]
    rng = np.random.default_rng(11)
    cuts = sorted({*rng.integers(8, len(data), 25).tolist(), 9, 30, len(data) - 1})
    previous = 0
    for cut in cuts:
        bag = tmp_path / f"cut{cut}"
        bag.mkdir()
        shutil.copy(full / "metadata.yaml", bag)
        (bag / "full.mcap").write_bytes(data[:cut])
        recovered = recover_bag(bag)
        got = raw_topic(bag)
        assert got == sent[: len(got)], cut
        assert recovered.messages.get("/imu_array/rates", 0) == len(got)
        chunks_before = 250 * (len(got) // 250)
        assert len(got) >= chunks_before >= previous - 250, cut  # never fewer than a chunk
        previous = len(got)
    assert previous == 2000  # a cut in the summary loses nothing


@pytest.mark.parametrize("k", [0, 4, 11])
def test_a_cut_at_any_byte_of_a_message_keeps_exactly_the_messages_before_it(
    tmp_path: Path, k: int
) -> None:
    """The chunk being written ends inside message k's record (its header, its fields or its
    data): the k messages before are kept whole, message k is not, whether the chunk's length
    says more than the whole file (k in the first chunk) or than its rest (k in the second)."""
    full = tmp_path / "full"
    with DurableBagWriter(full) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        for i in range(12):
            bag.write_raw(RATES_TOPIC, T0 + i * 1_000_000, message(i))
            if i == 5:
                bag.flush()
    data = (full / "full.mcap").read_bytes()
    sent = [message(i) for i in range(12)]
    end = data.index(sent[k]) + len(sent[k])
    start = end - len(sent[k]) - 31  # opcode, length, channel, sequence, log and publish time
    assert data[start] == 0x05  # a message record
    cut = tmp_path / "cut.mcap"
    for at in range(start, end + 1):
        cut.write_bytes(data[:at])
        kept = k + (at == end)
        got = []
        with pytest.raises(BagError) as info:
            got.extend(m.stamp_ns for m in read_rates(cut))
        assert got == [T0 + i * 1_000_000 for i in range(kept)], at
        assert at == end or "stops mid-record" in str(info.value)
        if kept:
            assert isinstance(info.value, BagTruncated) and info.value.messages == kept
        else:  # no message of the topic came before the break
            assert "not in bag" in str(info.value)
    for at in (start, start + 9, end - 1, end):
        bag = tmp_path / f"bag{at}"
        bag.mkdir()
        shutil.copy(full / "metadata.yaml", bag)
        (bag / "full.mcap").write_bytes(data[:at])
        kept = k + (at == end)
        assert recover_bag(bag).messages == ({"/imu_array/rates": kept} if kept else {})
        assert raw_topic(bag) == sent[:kept]


def test_a_message_record_shorter_than_its_fields_is_a_one_line_error(tmp_path: Path) -> None:
    """Damage, not a cut: a message record in a chunk whose length (0) cannot hold the
    message's own fields. Reading and recovering the (truncated) bag say so in one line."""
    full = tmp_path / "full"
    with DurableBagWriter(full) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        for i in range(12):
            bag.write_raw(RATES_TOPIC, T0 + i * 1_000_000, message(i))
    data = bytearray((full / "full.mcap").read_bytes())
    start = data.index(message(5)) - 31
    assert data[start] == 0x05  # a message record
    data[start + 1 : start + 9] = bytes(8)
    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(full / "metadata.yaml", bag)
    (bag / "full.mcap").write_bytes(data[:-100])
    before = (bag / "full.mcap").read_bytes()
    with pytest.raises(BagError) as info:
        list(read_rates(bag))
    assert str(info.value).startswith(f"cannot read bag {bag}: full.mcap: ")
    assert "\n" not in str(info.value) and not isinstance(info.value, BagTruncated)
    with pytest.raises(BagError, match="is left as it was") as info:
        recover_bag(bag)
    assert "\n" not in str(info.value)
    assert (bag / "full.mcap").read_bytes() == before
    assert not list(tmp_path.glob(".*"))


def test_over_a_file_size_limit_the_bag_keeps_what_was_written(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    # each message is about 150 bytes: a flush at 400 fits in 200 kB, 3000 messages do not
    proc = run_writer(bag, flush_at=400, total=200_000, fsize=200_000)
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert "File too large" in last and "record --recover" in last, proc.stderr
    # the count said is what is on disk (full chunks reach it between flushes), not the
    # last flush's 400: exactly what the recovery keeps
    said = int(last.split("; the ")[1].split()[0])
    assert said >= 400 and last.endswith(f"messages on disk are kept: `record --recover "
                                         f"{bag}` completes the bag")
    with pytest.raises(BagTruncated) as info:
        list(read_rates(bag))
    assert info.value.messages == said
    result = recover_bag(bag)
    assert result.messages["/imu_array/rates"] == said
    got = raw_topic(bag)
    assert got == [message(i) for i in range(len(got))]
    assert mcap_count(bag) == len(got)


def test_a_rosbag2_recording_cut_short_without_its_metadata_is_recovered(
    real_bags: Path, tmp_path: Path
) -> None:
    """A bag the rosbag2 C++ recorder wrote (test_msgs and service-event types, their
    definitions embedded), as `ros2 bag record` leaves it when killed: no metadata.yaml, the
    MCAP file without its summary. (Its /events/write_split topic, which has no message, is
    declared only in the summary, so the cut loses it.)"""
    src = real_bags / "rosbag2_mcap" / "bag_with_topics_and_service_events"
    want = raw_by_topic(src)
    bag = tmp_path / "cut"
    bag.mkdir()
    [f] = src.glob("*.mcap")
    data = f.read_bytes()
    (bag / f.name).write_bytes(data[: data.rindex(b"\x89MCAP0\r\n") - 200])
    result = recover_bag(bag)
    assert result.recovered
    assert result.messages == {t: len(m) for t, (_ty, m) in want.items()}
    assert raw_by_topic(bag) == want  # every message, byte for byte, with its type
    assert mcap_count(bag) == sum(len(m) for _ty, m in want.values())
    with Reader(src) as r:
        digests = {c.topic: c.digest for c in r.connections if c.topic in want}
    with Reader(bag) as r:  # the type hashes came along (the channels' topic_type_hash)
        assert {c.topic: c.digest for c in r.connections} == digests


def raw_by_topic(bag: Path) -> dict[str, tuple[str, list[bytes]]]:
    out: dict[str, tuple[str, list[bytes]]] = {}
    with Reader(bag) as r:
        for conn, _t, raw in r.messages():
            out.setdefault(conn.topic, (conn.msgtype, []))[1].append(bytes(raw))
    return out


def _not_a_bag(tmp: Path, kind: str) -> Path:
    if kind == "db3":
        (tmp / "x.db3").write_bytes(b"x")
        return tmp / "x.db3"
    (tmp / kind).mkdir()
    if kind == "junk":
        (tmp / "junk" / "junk.mcap").write_bytes(b"not mcap")
    return tmp / kind


@pytest.mark.parametrize(
    ("kind", "message"),
    [("missing", "bag not found"), ("db3", "only MCAP bags"), ("empty", "no .mcap file"),
     ("junk", "not an MCAP file")],
)
def test_recover_refuses_what_it_cannot_complete_in_one_line(
    tmp_path: Path, kind: str, message: str
) -> None:
    path = tmp_path / "missing" if kind == "missing" else _not_a_bag(tmp_path, kind)
    with pytest.raises(BagError, match=message) as info:
        recover_bag(path)
    assert "\n" not in str(info.value)
    assert not list(tmp_path.glob(".*")), "no work folder left behind"


def test_record_recover_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                     ) -> None:
    bag = tmp_path / "bag"
    assert run_writer(bag, flush_at=10, total=20).returncode == 0
    assert record.main([str(bag), "--recover"]) == 0
    assert "recovered 10 messages" in capsys.readouterr().err
    assert record.main([str(bag), "--recover"]) == 0
    assert "is complete; nothing to recover" in capsys.readouterr().err
    assert record.main([str(tmp_path / "nothing"), "--recover"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("record: error: bag not found") and "\n" not in err


def test_overwrite_replaces_an_old_bag_and_a_bag_is_not_overwritten_by_default(
    tmp_path: Path,
) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    with pytest.raises(BagError, match="exists already"):
        DurableBagWriter(bag)
    with DurableBagWriter(bag, overwrite=True) as w:
        w.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        w.write_raw(RATES_TOPIC, T0, message(0))
    assert raw_topic(bag) == [message(0)]


def _small_bag(path: Path, count: int = 20, flush_at: int = 10) -> None:
    with DurableBagWriter(path) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        bag.flush()  # a flush before any message: no empty chunk may come of it
        for i in range(count):
            bag.write_raw(RATES_TOPIC, T0 + i * 1_000_000, message(i))
            if i + 1 == flush_at:
                bag.flush()


def test_flushes_never_write_an_empty_chunk(tmp_path: Path) -> None:
    _small_bag(tmp_path / "bag")
    [f] = (tmp_path / "bag").glob("*.mcap")
    with f.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and len(summary.chunk_indexes) == 2
    assert all(0 < c.message_start_time <= c.message_end_time < 2**63 - 1
               for c in summary.chunk_indexes)


def test_recover_leaves_the_other_files_of_the_folder_alone(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    _small_bag(bag)
    (bag / "notes.txt").write_text("the robot's log")
    data = (bag / "bag.mcap").read_bytes()
    (bag / "bag.mcap").write_bytes(data[:-3])
    assert recover_bag(bag).recovered
    assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "metadata.yaml", "notes.txt"]
    assert (bag / "notes.txt").read_text() == "the robot's log"
    assert raw_topic(bag) == [message(i) for i in range(20)]


def test_a_kill_inside_a_flush_leaves_its_temporary_metadata_and_recover_removes_it(
    tmp_path: Path,
) -> None:
    """SIGKILL between writing metadata.yaml's temporary file and its rename (seen in CI):
    the bag still reads, and recovery leaves the folder as a bag folder."""
    bag = tmp_path / "bag"
    _small_bag(bag)
    data = (bag / "bag.mcap").read_bytes()
    (bag / "bag.mcap").write_bytes(data[:-3])
    (bag / METADATA_TMP).write_text("rosbag2_bagfile_information:\n  version: 9\n")  # half
    assert recover_bag(bag).recovered
    assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "metadata.yaml"]
    assert raw_topic(bag) == [message(i) for i in range(20)]


@pytest.mark.parametrize("keep", range(8))
def test_a_file_cut_inside_its_opening_magic_recovers_to_an_empty_bag(
    tmp_path: Path, keep: int
) -> None:
    bag = tmp_path / "bag"
    _small_bag(bag)
    data = (bag / "bag.mcap").read_bytes()
    (bag / "bag.mcap").write_bytes(data[:keep])
    result = recover_bag(bag)
    assert result.recovered and result.messages == {}
    assert mcap_count(bag) == 0 and raw_topic(bag) == []


def test_a_metadata_file_that_disagrees_with_a_complete_bag_is_rebuilt(tmp_path: Path) -> None:
    """A close that failed after the MCAP file was complete (a full disk while writing
    metadata.yaml) leaves the metadata of the last flush: recover rebuilds it."""
    bag = tmp_path / "bag"
    _small_bag(bag)
    meta = bag / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    info["rosbag2_bagfile_information"]["topics_with_message_count"][0]["message_count"] = 10
    meta.write_text(yaml.safe_dump(info))
    assert recover_bag(bag).recovered
    with Reader(bag) as r:
        assert [c.msgcount for c in r.connections] == [20]
    assert not recover_bag(bag).recovered  # and now it agrees
