"""The specialised CDR codecs of bagio against rosbags' own serializer and deserializer."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from skewed_imu_fdi.cli import replay as replay_cli
from skewed_imu_fdi.cli.simulate import write_scenario_bag
from skewed_imu_fdi.core.engine import FdiConfig
from skewed_imu_fdi.core.status import Status
from skewed_imu_fdi.io import bags as bagio
from skewed_imu_fdi.io import reader
from skewed_imu_fdi.io.bags import BagError, BagWriter, JointStateDecoder, decode_joint_state
from skewed_imu_fdi.tools.bench import scenario, shared_parameters

REPO = Path(__file__).resolve().parents[1]
STORE = bagio.TYPESTORE
JS = bagio.JOINT_STATE_TYPE
IMU = bagio.IMU_TYPE
ALPHABET = list("abcXYZ019_-/ .") + ["é", "ß", "Ω", "中", "文", "🚀", "\u200b"]
SPECIAL = [np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, -1.7976931348623157e308]


def rand_text(rng: np.random.Generator, max_len: int) -> str:
    return "".join(rng.choice(ALPHABET, size=int(rng.integers(0, max_len + 1))))


def rand_floats(rng: np.random.Generator, size: int) -> np.ndarray:
    """Normal values mixed with NaN (also with odd payloads), infinities, -0.0, subnormals."""
    x = rng.normal(0.0, 1.0, size) * 10.0 ** rng.integers(-12, 12, size)
    pick = rng.random(size)
    x[pick < 0.25] = rng.choice(SPECIAL, size=int((pick < 0.25).sum()))
    raw_bits = rng.integers(0, 2**64, size, dtype=np.uint64).view(np.float64)
    x[pick > 0.9] = raw_bits[pick > 0.9]  # any bit pattern, NaN payloads included
    return x


def bits(x: np.ndarray) -> list[int]:
    return np.asarray(x, dtype=np.float64).view(np.uint64).tolist()


def rand_joint_state(rng: np.random.Generator, prev: Any = None) -> Any:
    """A random JointState; with a previous one, often the same names and frame_id."""
    if prev is not None and rng.random() < 0.6:
        frame_id, names = prev.header.frame_id, list(prev.name)
        if rng.random() < 0.2:  # same length, other text: the cached prefix must not match
            frame_id = frame_id[::-1] if len(frame_id) > 1 else frame_id + "x"
    else:
        frame_id = rand_text(rng, 9)
        names = [rand_text(rng, 12) for _ in range(int(rng.integers(0, 21)))]
    arrays = [rand_floats(rng, int(rng.integers(0, 21))) for _ in range(3)]
    sec = int(rng.choice([-(2**31), 2**31 - 1, 0, int(rng.integers(-(2**31), 2**31))]))
    nanosec = int(rng.choice([0, 2**32 - 1, int(rng.integers(0, 2**32))]))
    T = STORE.types
    return T[JS](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
        ),
        name=names,
        position=arrays[0],
        velocity=arrays[1],
        effort=arrays[2],
    )


def assert_same_as_rosbags(got: Any, raw: bytes, typestore: Any = STORE) -> None:
    ref = typestore.deserialize_cdr(raw, JS)
    assert got is not None
    stamp, frame_id, names, vel = got
    assert stamp == bagio.stamp_to_ns(ref.header.stamp)
    assert frame_id == ref.header.frame_id
    assert type(names) is list and names == list(ref.name)
    assert vel.dtype == np.float64 and vel.flags.writeable and vel.flags.owndata
    assert bits(vel) == bits(ref.velocity)


# ---------------------------------------------------------------------------------------------
# JointState decoder
# ---------------------------------------------------------------------------------------------


def test_decoder_matches_rosbags_on_random_messages() -> None:
    rng = np.random.default_rng(20240611)
    decoder = JointStateDecoder()  # one instance: the cached-prefix path is exercised too
    prev = None
    frame_lengths = set()
    for _ in range(2000):
        msg = rand_joint_state(rng, prev)
        prev = msg
        raw = bytes(STORE.serialize_cdr(msg, JS, little_endian=True))
        frame_lengths.add(len(msg.header.frame_id.encode()) % 8)
        assert_same_as_rosbags(decoder(raw), raw)
        assert_same_as_rosbags(decode_joint_state(memoryview(raw)), raw)
    assert frame_lengths == set(range(8))  # every alignment shift after frame_id was seen


def test_decoder_declines_big_endian_and_other_encapsulations() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        msg = rand_joint_state(rng)
        raw = bytes(STORE.serialize_cdr(msg, JS, little_endian=False))
        assert raw[:2] == b"\x00\x00"
        assert decode_joint_state(raw) is None
        le = bytes(STORE.serialize_cdr(msg, JS, little_endian=True))
        assert decode_joint_state(le) is not None
        for head in (b"\x00\x07", b"\x00\x03", b"\x01\x01"):  # XCDR2, PL_CDR_LE, garbage
            assert decode_joint_state(head + le[2:]) is None


def test_decoder_accepts_only_what_rosbags_accepts_identically() -> None:
    """Truncated and corrupted messages: declined, or decoded exactly as rosbags does."""
    rng = np.random.default_rng(11)
    accepted = declined = 0
    for _ in range(300):
        raw = bytearray(STORE.serialize_cdr(rand_joint_state(rng), JS, little_endian=True))
        variants = [bytes(raw[:k]) for k in range(0, len(raw), max(1, len(raw) // 12))]
        variants.append(bytes(raw) + b"\x00" * int(rng.integers(1, 9)))
        for _ in range(6):
            bad = bytearray(raw)
            bad[int(rng.integers(2, len(bad)))] = int(rng.integers(0, 256))
            variants.append(bytes(bad))
        for data in variants:
            got = JointStateDecoder()(data)
            if got is None:
                declined += 1
                continue
            accepted += 1
            assert_same_as_rosbags(got, data)
    assert accepted > 100 and declined > 100


def test_decoder_declines_invalid_utf8_and_missing_terminators() -> None:
    names = ["gyro_1", "gyro_2"]
    raw = bytes(STORE.serialize_cdr(bagio.joint_state(5, "imu_array", names, [1.0, 2.0]), JS))
    assert decode_joint_state(raw) is not None
    for needle, bad in ((b"gyro_2", b"gyro\xff2"), (b"imu_array\x00", b"imu_arrayX"),
                        (b"gyro_1\x00", b"gyro_1X")):
        data = raw.replace(needle, bad)
        assert decode_joint_state(data) is None
        with pytest.raises(SerdeError):  # rosbags rejects it too
            STORE.deserialize_cdr(data, JS)


# ---------------------------------------------------------------------------------------------
# Imu encoder
# ---------------------------------------------------------------------------------------------


def test_imu_encoder_matches_rosbags_byte_for_byte() -> None:
    rng = np.random.default_rng(77)
    lengths = set()
    for _ in range(2000):
        frame_id = rand_text(rng, 20)
        lengths.add(len(frame_id.encode()) % 8)
        stamp = int(rng.choice([0, 2**31 * 10**9 - 1, int(rng.integers(0, 2**31 * 10**9))]))
        w, cov = rand_floats(rng, 3), rand_floats(rng, 9)
        ref = bytes(STORE.serialize_cdr(bagio.imu(stamp, frame_id, w, cov), IMU))
        assert bagio.encode_imu(stamp, frame_id, w, cov) == ref
        assert bagio.encode_imu(stamp, frame_id, w.tolist(), cov.reshape(3, 3)) == ref
    assert lengths == set(range(8))


def test_diagnostic_array_encoder_matches_rosbags_byte_for_byte() -> None:
    """fdi/statistics' encoder against rosbags, over every string alignment and status
    count (none, one, many), every level and empty value lists."""
    rng = np.random.default_rng(78)
    pads = set()
    for _ in range(500):
        statuses = []
        for _ in range(int(rng.integers(0, 5))):
            values = [(rand_text(rng, 9), rand_text(rng, 12))
                      for _ in range(int(rng.integers(0, 4)))]
            name = rand_text(rng, 15)
            pads.add(len(name.encode()) % 4)
            statuses.append(Status(int(rng.integers(0, 4)), name, rand_text(rng, 30),
                                         rand_text(rng, 7), values))
        stamp = int(rng.integers(0, 2**31 * 10**9))
        ref = bytes(STORE.serialize_cdr(bagio.diagnostic_array(stamp, statuses),
                                        bagio.DIAGNOSTIC_ARRAY_TYPE))
        assert bagio.encode_diagnostic_array(stamp, statuses) == ref
    assert pads == set(range(4))
    with pytest.raises(BagError, match="level 4 is not OK, WARN, ERROR or STALE"):
        bagio.diagnostic_array(0, [Status(4, "n", "m", "h", [])])
    with pytest.raises(BagError, match="level 4 is not OK, WARN, ERROR or STALE"):
        bagio.encode_diagnostic_array(0, [Status(4, "n", "m", "h", [])])


def test_imu_encoder_rejects_what_rosbags_cannot_write(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic("fdi/imu", IMU)
        bag.add_topic("rates", JS)
        for args in ((-1, "f", [0, 0, 0], [0] * 9), (2**31 * 10**9, "f", [0, 0, 0], [0] * 9),
                     (0, "f", [0, 0], [0] * 9), (0, "f", [0, 0, 0], [0] * 8),
                     (0, "\udc80", [0, 0, 0], [0] * 9)):
            with pytest.raises(BagError):
                bagio.encode_imu(*args)
            with pytest.raises(BagError):
                bag.write_imu("fdi/imu", *args)
            with pytest.raises(BagError):  # the rosbags route fails on the same input
                bag.write("fdi/imu", max(args[0], 0), bagio.imu(*args))
        with pytest.raises(BagError, match="takes sensor_msgs/msg/JointState"):
            bag.write_imu("rates", 0, "f", [0, 0, 0], [0] * 9)


# ---------------------------------------------------------------------------------------------
# Bags
# ---------------------------------------------------------------------------------------------


def raw_messages(path: Path) -> list[tuple[str, str, int, bytes]]:
    with Reader(path) as reader:
        return [(c.topic, c.msgtype, t, bytes(d)) for c, t, d in reader.messages()]


def test_every_message_of_a_bagwriter_bag(tmp_path: Path) -> None:
    """Rates from simulate's writer decode as rosbags decodes them; Imu messages written by
    write_imu are the bytes that write makes."""
    bag = tmp_path / "sim"
    write_scenario_bag(scenario(6, 300), bag)
    rng = np.random.default_rng(5)
    out = tmp_path / "imu"
    with BagWriter(out) as writer:
        writer.add_topic("a", IMU)
        writer.add_topic("b", IMU)
        for k in range(300):
            frame_id = rand_text(rng, 11)
            w, cov = rand_floats(rng, 3), rand_floats(rng, 9)
            writer.write("a", k, bagio.imu(k, frame_id, w, cov))
            writer.write_imu("b", k, frame_id, w, cov)

    decoder = JointStateDecoder()
    rates = [m for m in raw_messages(bag) if m[1] == JS]
    assert len(rates) == 300
    for _, _, _, raw in rates:
        assert_same_as_rosbags(decoder(raw), raw)
    via_rosbags = list(bagio.read_messages(bag, "imu_array/rates"))
    fast = list(bagio.read_rates(bag))
    assert len(fast) == len(via_rosbags)
    for got, (_, log_ns, ref) in zip(fast, via_rosbags, strict=True):
        assert got.stamp_ns == bagio.stamp_to_ns(ref.header.stamp)
        assert got.log_time_ns == log_ns
        assert (got.frame_id, got.names) == (ref.header.frame_id, list(ref.name))
        assert bits(got.velocities) == bits(ref.velocity)

    msgs = raw_messages(out)
    a = [(t, d) for topic, _, t, d in msgs if topic == "/a"]
    b = [(t, d) for topic, _, t, d in msgs if topic == "/b"]
    assert len(a) == 300 and a == b
    with reader._Bag(bag) as opened:
        assert all(opened.is_jazzy_cdr(c) for c in opened.connections)


def _custom_joint_state_bag(path: Path, definition: str, msgs: list[dict]) -> Any:
    """A bag whose embedded JointState definition is ``definition``; returns its store."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg("int32 sec\nuint32 nanosec", "builtin_interfaces/msg/Time"))
    store.register(get_types_from_msg("builtin_interfaces/Time stamp\nstring frame_id",
                                      "std_msgs/msg/Header"))
    store.register(get_types_from_msg(definition, JS))
    T = store.types
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        conn = writer.add_connection("/imu_array/rates", JS, typestore=store)
        for k, fields in enumerate(msgs):
            head = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=k, nanosec=0), frame_id="f")
            writer.write(conn, k, store.serialize_cdr(T[JS](header=head, **fields), JS))
    return store


def test_other_definitions_of_joint_state_go_to_rosbags(tmp_path: Path) -> None:
    vel = [np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0])]
    empty = np.zeros(0)
    # velocity before position: the Jazzy layout would parse it, with the wrong meaning
    swapped = "std_msgs/Header header\nstring[] name\nfloat64[] velocity\nfloat64[] position\n" \
              "float64[] effort"
    _custom_joint_state_bag(tmp_path / "swapped", swapped, [
        {"name": ["a", "b", "c"], "velocity": v, "position": empty, "effort": empty} for v in vel])
    got = list(bagio.read_rates(tmp_path / "swapped"))
    assert [m.velocities.tolist() for m in got] == [v.tolist() for v in vel]

    # the Jazzy definition written out by another tool: same type hash, the fast path
    jazzy = "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n" \
            "float64[] effort"
    _custom_joint_state_bag(tmp_path / "jazzy", jazzy, [
        {"name": ["a", "b", "c"], "position": empty, "velocity": v, "effort": empty} for v in vel])
    for name, fast in (("swapped", False), ("jazzy", True)):
        with reader._Bag(tmp_path / name) as opened:
            conn = opened.select("imu_array/rates")[0]
            assert opened.is_jazzy_cdr(conn) is fast
    got = list(bagio.read_rates(tmp_path / "jazzy"))
    assert [m.velocities.tolist() for m in got] == [v.tolist() for v in vel]


def test_big_endian_rates_in_a_bag_are_read_by_rosbags(tmp_path: Path) -> None:
    ids = ["g1", "g2", "g3", "g4"]
    values = np.random.default_rng(1).normal(size=(5, 4))
    with BagWriter(tmp_path / "be") as bag:
        bag.add_topic("imu_array/rates", JS)
        for k in range(5):
            msg = bagio.joint_state(k, "imu_array", ids, values[k])
            bag.write_raw("imu_array/rates", k, STORE.serialize_cdr(msg, JS, little_endian=False))
    got = list(bagio.read_rates(tmp_path / "be"))
    assert [m.names for m in got] == [ids] * 5
    assert np.array_equal(np.array([m.velocities for m in got]), values)


def test_ros1_bags_never_take_the_fast_path(real_bags: Path) -> None:
    with reader._Bag(real_bags / "ros1_imu" / "sparkfun_razor.bag") as opened:
        assert opened.ros1 and opened.connections
        assert not any(opened.is_jazzy_cdr(c) for c in opened.connections)


# ---------------------------------------------------------------------------------------------
# replay --output: the bytes rosbags would have written
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["single_fault_dodecahedron6", "double_fault_dodecahedron6",
                                  "synthetic_n12"])
def test_replay_output_is_what_rosbags_writes(tmp_path: Path, name: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    if name == "synthetic_n12":
        bag = tmp_path / "in"
        write_scenario_bag(scenario(12, 400), bag)
        config = FdiConfig.from_parameters(shared_parameters(12))
    else:
        bag = REPO / "bags" / name
        if not (bag / "metadata.yaml").is_file():
            pytest.skip(f"bags/{name} is not in this checkout")
        exp = json.loads((REPO / "bags" / f"{name}.expected.json").read_text())
        config = replay_cli.fdi_config_from_file(REPO / exp["scenario"])
    fast = replay_cli.replay(bag, config, output=tmp_path / "fast")
    with monkeypatch.context() as m:
        m.delattr(BagWriter, "write_imu")  # replay then writes rosbags' Imu messages
        slow = replay_cli.replay(bag, config, output=tmp_path / "rosbags")
    assert fast.summary == slow.summary
    got, ref = raw_messages(tmp_path / "fast"), raw_messages(tmp_path / "rosbags")
    assert len(got) == len(ref) and sum(1 for m in got if m[0] == "/fdi/imu") > 100
    assert got == ref
    for _, _, msg in bagio.read_messages(tmp_path / "fast", "fdi/imu"):
        assert msg.header.frame_id == config.frame_id
        assert msg.orientation_covariance[0] == -1.0


@pytest.mark.parametrize("frame_id", ["", "imu", "base_link_x", "ü", "a" * 8])
def test_encode_imu_rows_makes_encode_imus_bytes(frame_id: str) -> None:
    from skewed_imu_fdi.io.cdr import encode_imu, encode_imu_rows

    rng = np.random.default_rng(len(frame_id))
    stamps = rng.integers(0, 2**31 * 10**9, size=40)
    W, C = rng.normal(size=(40, 3)), rng.normal(size=(40, 3, 3))
    want = [encode_imu(int(s), frame_id, w, c.ravel())
            for s, w, c in zip(stamps, W, C, strict=True)]
    assert [bytes(b) for b in encode_imu_rows(stamps, frame_id, W, C)] == want
    shared = [encode_imu(int(s), frame_id, w, C[0].ravel()) for s, w in zip(stamps, W, strict=True)]
    assert [bytes(b) for b in encode_imu_rows(stamps, frame_id, W, C[0])] == shared
    with pytest.raises(BagError, match="int32"):
        encode_imu_rows(np.array([2**31 * 10**9]), frame_id, W[:1], C[:1])


def test_diagnostic_texts_remembered_across_messages_encode_the_same(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The encoder keeps the CDR of texts it has seen: the same texts at other alignments,
    in later messages, and with the memory full (nothing more kept) encode as rosbags does."""
    from skewed_imu_fdi.io import cdr

    rng = np.random.default_rng(5)
    texts = [rand_text(rng, 6) for _ in range(12)]
    for kept in (cdr._STRINGS_KEPT, 0):
        monkeypatch.setattr(cdr, "_STRINGS_KEPT", kept)
        for _ in range(200):
            pick = [texts[int(i)] for i in rng.integers(0, len(texts), size=9)]
            statuses = [Status(int(rng.integers(0, 4)), pick[0], pick[1], pick[2],
                                     [(pick[3], pick[4]), (pick[5], pick[6])]),
                        Status(0, pick[7], "", pick[8], [])]
            ref = bytes(STORE.serialize_cdr(bagio.diagnostic_array(7, statuses),
                                            bagio.DIAGNOSTIC_ARRAY_TYPE))
            assert bagio.encode_diagnostic_array(7, statuses) == ref


@pytest.mark.parametrize("frame_id", ["imu_array", "ü"])
def test_write_imu_many_writes_the_bag_write_imu_writes(tmp_path: Path, frame_id: str) -> None:
    """Runs of IMU messages written as one run of MCAP records: the same file, byte for byte,
    over several chunks (rosbags closes one past 1 MiB), between messages of other topics."""
    rng = np.random.default_rng(len(frame_id))
    B = 9000  # about 3 MB of fdi/imu
    stamps = np.cumsum(rng.integers(1, 5_000_000, size=B)).astype(np.int64)
    W, C = rng.normal(size=(B, 3)), rng.normal(size=(B, 3, 3))
    cuts = [0, 1, 2, 700, 701, 4100, 4101, 8000, B]
    bags = {}
    for way in ("one by one", "in runs"):
        bags[way] = tmp_path / way.replace(" ", "_") / "bag"  # the same name: the same file
        with BagWriter(bags[way]) as bag:
            bag.add_topic("fdi/imu", IMU)
            bag.add_topic("/diagnostics", bagio.DIAGNOSTIC_ARRAY_TYPE)
            for a, b in zip(cuts, cuts[1:], strict=False):
                if way == "in runs":
                    bag.write_imu_many("fdi/imu", stamps[a:b], frame_id, W[a:b], C[a:b])
                else:
                    for k in range(a, b):
                        bag.write_imu("fdi/imu", int(stamps[k]), frame_id, W[k], C[k].ravel())
                bag.write_raw("/diagnostics", int(stamps[b - 1]),
                              bagio.encode_diagnostic_array(int(stamps[b - 1]), []))
    for name in ("metadata.yaml", "bag.mcap"):
        assert (bags["in runs"] / name).read_bytes() == (bags["one by one"] / name).read_bytes()
    with Reader(bags["in runs"]) as r:
        assert len(r.storage.storages[0].chunks) >= 3
        assert sum(1 for _ in r.messages()) == B + len(cuts) - 1


def test_write_imu_many_alone_keeps_the_bags_time_range(tmp_path: Path) -> None:
    """A bag of fdi/imu only (the first and last messages written in runs): the same
    metadata.yaml (starting time, duration) and file as written one message at a time."""
    stamps = np.arange(5_000, 9_001, 1_000, dtype=np.int64)
    W, C = np.ones((5, 3)), np.eye(3)
    for way in ("one", "many"):
        with BagWriter(tmp_path / way / "bag") as bag:
            bag.add_topic("fdi/imu", IMU)
            if way == "many":
                bag.write_imu_many("fdi/imu", stamps[:2], "f", W[:2], C)
                bag.write_imu_many("fdi/imu", stamps[2:2], "f", W[:0], C)  # none: nothing
                bag.write_imu_many("fdi/imu", stamps[2:], "f", W[2:], C)
            else:
                for k in range(5):
                    bag.write_imu("fdi/imu", int(stamps[k]), "f", W[k], C.ravel())
    for name in ("metadata.yaml", "bag.mcap"):
        assert (tmp_path / "many" / "bag" / name).read_bytes() == \
            (tmp_path / "one" / "bag" / name).read_bytes()
    meta = (tmp_path / "many" / "bag" / "metadata.yaml").read_text()
    assert "nanoseconds: 4000" in meta and "nanoseconds_since_epoch: 5000" in meta


def test_write_imu_many_refuses_shapes_in_one_line(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic("fdi/imu", IMU)
        for rates, cov in ((np.ones((4, 2)), np.eye(3)), (np.ones((4, 3)), np.eye(2))):
            with pytest.raises(BagError, match="cannot serialize sensor_msgs/msg/Imu") as exc:
                bag.write_imu_many("fdi/imu", np.arange(1, 5), "f", rates, cov)
            assert "\n" not in str(exc.value)
        with pytest.raises(BagError, match="negative log time"):
            bag.write_imu_many("fdi/imu", np.array([3, -1]), "f", np.ones((2, 3)), np.eye(3))


def test_write_imu_many_after_a_chunk_went_past_its_size(tmp_path: Path) -> None:
    """Topics added late can take the pending chunk past 1 MiB before a message closes it:
    the next message then closes it, in runs as one at a time."""
    for way in ("one", "many"):
        with BagWriter(tmp_path / way / "bag") as bag:
            bag.add_topic("/pad", "std_msgs/msg/String")
            chunk = bag._open_writer().storage.chunk
            room = 2**20 - chunk.bio.tell() - 31 - 10  # a String that leaves 10 bytes
            bag.write_raw("/pad", 1, b"\x00\x01\x00\x00" + (room - 7).to_bytes(4, "little")
                          + b"x" * (room - 8) + b"\x00")
            bag.add_topic("fdi/imu", IMU)  # its schema and channel records: past 1 MiB
            assert bag._open_writer().storage.chunk.bio.tell() > 2**20
            stamps = np.arange(2000, 2010, dtype=np.int64)
            if way == "many":
                bag.write_imu_many("fdi/imu", stamps, "f", np.ones((10, 3)), np.eye(3))
            else:
                for s in stamps.tolist():
                    bag.write_imu("fdi/imu", s, "f", np.ones(3), np.eye(3).ravel())
    assert (tmp_path / "many" / "bag" / "bag.mcap").read_bytes() == \
        (tmp_path / "one" / "bag" / "bag.mcap").read_bytes()
