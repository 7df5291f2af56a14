"""Reading the rates a chunk at a time (`mcap_fast.fast_chunks`, `read_rates_blocks`): the
same messages, values and order as one message at a time, on every committed bag, on bags
that mix layouts, encodings and lengths, and on chunks whose message index cannot be
trusted (those are read record by record)."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from test_cdr import STORE, rand_joint_state

from skewed_imu_fdi.io import bags as bagio
from skewed_imu_fdi.io import mcap_fast
from skewed_imu_fdi.io.bags import BagWriter
from skewed_imu_fdi.io.mcap_fast import fast_chunks, fast_messages

REPO = Path(__file__).resolve().parents[1]
BAGS = sorted(p for p in (REPO / "bags").iterdir() if (p / "metadata.yaml").is_file())
REAL = sorted(p.parent for p in (REPO / "bags" / "real" / "rosbag2_mcap").glob("*/metadata.yaml"))
JS = bagio.JOINT_STATE_TYPE
IDS = ["gyro_1", "gyro_2", "gyro_3", "gyro_4", "gyro_5", "gyro_6"]


def flat_chunks(path: Path, first_only: bool = False) -> tuple[list, list]:
    """(theirs, ours): fast_messages' and fast_chunks' (connection id, log time, bytes)."""
    with Reader(path) as r:
        conns = r.connections[:1] if first_only else r.connections
        theirs = [(c.id, t, bytes(d)) for c, t, d in fast_messages(r, conns)]
        ours = [(m.conns[int(m.which[i])].id, int(m.log_times[i]), m.raw(i))
                for m in fast_chunks(r, conns) for i in range(len(m))]
    return theirs, ours


def flat_blocks(path: Path) -> list[tuple[int, int, str, list[str], bytes]]:
    out = []
    for b in bagio.read_rates_blocks(path):
        assert b.stamps_ns.dtype == np.int64 and b.velocities.dtype == np.float64
        assert b.velocities.shape[0] == b.stamps_ns.shape[0] == b.log_times_ns.shape[0]
        for s, t, v in zip(b.stamps_ns.tolist(), b.log_times_ns.tolist(), b.velocities,
                           strict=True):
            out.append((s, t, b.frame_id, list(b.names), v.tobytes()))
    return out


def flat_messages(path: Path) -> list[tuple[int, int, str, list[str], bytes]]:
    return [(m.stamp_ns, m.log_time_ns, m.frame_id, list(m.names), m.velocities.tobytes())
            for m in bagio.read_rates(path)]


@pytest.mark.parametrize("bag", BAGS + REAL, ids=lambda p: p.name)
def test_chunks_hold_the_messages_of_fast_messages(bag: Path) -> None:
    for path in (bag, *bag.glob("*.mcap")):
        for first_only in (False, True):
            theirs, ours = flat_chunks(path, first_only)
            assert ours == theirs


@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_blocks_hold_the_epochs_of_read_rates(bag: Path, monkeypatch: pytest.MonkeyPatch
                                              ) -> None:
    indexed = []
    real = mcap_fast._indexed

    def counting(*args: Any) -> Any:
        got = real(*args)
        indexed.append(got is not None)
        return got

    monkeypatch.setattr(mcap_fast, "_indexed", counting)
    blocks = list(bagio.read_rates_blocks(bag))
    assert len(blocks) == 1  # one chunk, one layout: one block
    assert flat_blocks(bag) == flat_messages(bag)
    assert indexed and all(indexed)  # rosbags' writer indexes every chunk: no record walk


def _mixed_bag(path: Path, rng: np.random.Generator) -> None:
    """Runs of one layout broken by messages of other names, frame ids, lengths, a
    big-endian one, non-finite values and random JointStates: over several chunks."""
    prev = None
    with BagWriter(path) as bag:
        bag.add_topic("imu_array/rates", JS)
        bag.add_topic("/other", JS)
        for k in range(6000):
            stamp = 1_000_000 + 1000 * k
            values = rng.normal(size=6)
            if k % 97 == 5:
                values[int(rng.integers(6))] = rng.choice([np.nan, np.inf, -np.inf])
            msg = bagio.joint_state(stamp, "imu_array", IDS, values)
            kind = rng.random()
            if kind < 0.02:
                msg = bagio.joint_state(stamp, "imu_array", IDS[:5], values[:5])
            elif kind < 0.03:
                msg = bagio.joint_state(stamp, "other_frame", IDS, values)
            elif kind < 0.04:
                msg = prev = rand_joint_state(rng, prev)
            elif kind < 0.045:
                bag.write_raw("imu_array/rates", stamp,
                              STORE.serialize_cdr(msg, JS, little_endian=False))
                continue
            elif kind < 0.05:  # the same layout's length with a longer frame id: not it
                msg = bagio.joint_state(stamp, "imu_arrayx", IDS[:5] + ["gyro_"], values)
            if k % 13 == 0:
                bag.write("/other", stamp, bagio.joint_state(stamp, "o", ["a"], values[:1]))
            bag.write("imu_array/rates", stamp, msg)


def test_a_bag_of_mixed_layouts(tmp_path: Path) -> None:
    bag = tmp_path / "mixed"
    _mixed_bag(bag, np.random.default_rng(11))
    with Reader(bag) as r:
        assert len(r.storage.storages[0].chunks) >= 2
    got, want = flat_blocks(bag), flat_messages(bag)
    assert got == want and len(want) == 6000
    blocks = list(bagio.read_rates_blocks(bag))
    # maximal runs: a block never follows one of the same names and frame id in a chunk...
    assert len(blocks) < 1000
    assert max(len(b.stamps_ns) for b in blocks) > 20
    for path in (bag, *bag.glob("*.mcap")):
        theirs, ours = flat_chunks(path)
        assert ours == theirs


def _index_changed(monkeypatch: pytest.MonkeyPatch, change: Any) -> list[bool]:
    """Every chunk's message index passed through `change` (bytes -> bytes); returns
    whether each chunk was then located through it."""
    real_index, real_indexed = mcap_fast._message_index, mcap_fast._indexed
    used: list[bool] = []
    monkeypatch.setattr(mcap_fast, "_message_index", lambda *a: change(real_index(*a)))

    def counting(*args: Any) -> Any:
        got = real_indexed(*args)
        used.append(got is not None)
        return got

    monkeypatch.setattr(mcap_fast, "_indexed", counting)
    return used


def _records(index: bytes) -> list[tuple[int, bytearray]]:
    out, pos = [], 0
    while pos < len(index):
        _, length, channel, _ = struct.unpack_from("<BQHI", index, pos)
        out.append((channel, bytearray(index[pos + 15 : pos + 9 + length])))
        pos += 9 + length
    return out


def _join(records: list[tuple[int, bytearray]]) -> bytes:
    return b"".join(struct.pack("<BQHI", 7, 6 + len(r), c, len(r)) + bytes(r)
                    for c, r in records)


def _drop_last(index: bytes) -> bytes:  # an index that misses a message record
    recs = _records(index)
    recs[0] = (recs[0][0], recs[0][1][:-16])
    return _join(recs)


def _shift_time(index: bytes) -> bytes:  # an index whose log time disagrees with its record
    recs = _records(index)
    struct.pack_into("<Q", recs[0][1], 0, struct.unpack_from("<Q", recs[0][1], 0)[0] + 1)
    return _join(recs)


def _wrong_offset(index: bytes) -> bytes:  # an index pointing into a record
    recs = _records(index)
    struct.pack_into("<Q", recs[0][1], 8, struct.unpack_from("<Q", recs[0][1], 8)[0] + 3)
    return _join(recs)


def _garbage(index: bytes) -> bytes:
    return b"\x07" + index[1:5] + b"\xff" * (len(index) - 5)


@pytest.mark.parametrize("change", [_drop_last, _shift_time, _wrong_offset, _garbage,
                                    lambda index: index[: len(index) // 2]],
                         ids=["missing", "time", "offset", "garbage", "cut"])
def test_an_index_that_disagrees_with_its_chunk_is_not_trusted(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, change: Any) -> None:
    bag = tmp_path / "mixed"
    _mixed_bag(bag, np.random.default_rng(5))
    want_messages = flat_chunks(bag)[0]
    want = flat_messages(bag)
    used = _index_changed(monkeypatch, change)
    assert flat_blocks(bag) == want
    assert used and not any(used)
    theirs, ours = flat_chunks(bag)
    assert ours == theirs == want_messages


def test_an_untouched_index_is_used(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = tmp_path / "mixed"
    _mixed_bag(bag, np.random.default_rng(5))
    used = _index_changed(monkeypatch, lambda index: index)
    assert flat_blocks(bag) == flat_messages(bag)
    assert used and all(used)


def test_chunks_that_overlap_in_time_are_merged_one_message_at_a_time(tmp_path: Path) -> None:
    """A late message logged before the previous chunk's last: rosbags merges the chunks
    message by message, and so must the chunks (then packed, not located by index)."""
    bag = tmp_path / "late"
    with BagWriter(bag) as w:
        w.add_topic("imu_array/rates", JS)
        w.add_topic("/pad", "std_msgs/msg/String")
        pad = STORE.types["std_msgs/msg/String"](data="x" * 1500)
        for k in range(1500):  # about 2.3 MB: rosbags closes a chunk at 1 MB
            stamp = 50 if k == 1200 else 1000 + 10 * k
            w.write("imu_array/rates", stamp, bagio.joint_state(stamp, "f", IDS, np.full(6, k)))
            w.write("/pad", stamp, pad)
    with Reader(bag) as r:
        part = r.storage.storages[0]
        assert len(part.chunks) >= 2
        assert mcap_fast._storage_chunks(part, part.connections) is None
    for first_only in (False, True):
        theirs, ours = flat_chunks(bag, first_only)
        assert len(theirs) >= 1500 and ours == theirs
    assert flat_blocks(bag) == flat_messages(bag)


@pytest.mark.parametrize("pack", [4096, 100])
def test_a_truncated_bag_in_blocks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                   pack: int) -> None:
    """A bag cut short: its messages before the break packed `PACK` at a time, every one
    of them out before BagTruncated."""
    from skewed_imu_fdi.io import reader

    monkeypatch.setattr(reader, "PACK", pack)
    bag = tmp_path / "mixed"
    _mixed_bag(bag, np.random.default_rng(2))
    data = next(bag.glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    got, want = [], []
    with pytest.raises(bagio.BagTruncated):
        for b in bagio.read_rates_blocks(cut):
            got.extend(zip(b.stamps_ns.tolist(), (v.tobytes() for v in b.velocities),
                           strict=True))
    with pytest.raises(bagio.BagTruncated):
        for m in bagio.read_rates(cut):
            want.append((m.stamp_ns, m.velocities.tobytes()))
    assert got == want and len(want) > 1000 and len(want) % 100


def test_replay_of_mixed_layouts_in_blocks_equals_epoch_by_epoch(tmp_path: Path) -> None:
    from test_block import assert_same_outputs, assert_same_summary

    from skewed_imu_fdi.cli import replay as replay_cli

    bag = tmp_path / "mixed"
    _mixed_bag(bag, np.random.default_rng(8))
    config = replay_cli.fdi_config_from_file(REPO / "config" / "dodecahedron6.yaml")
    outs = {}
    for per_epoch in (False, True):
        outs[per_epoch] = tmp_path / f"out-{per_epoch}"
        result = replay_cli.replay(bag, config, output=outs[per_epoch], per_epoch=per_epoch)
        outs[per_epoch, "summary"] = result.summary
    summary = outs[True, "summary"]
    assert summary["samples"] == 6000 and summary["rejected"]
    assert_same_summary(outs[False, "summary"], summary, "mixed")
    assert_same_outputs(outs[False], outs[True], "mixed")


def _split_bag(path: Path, parts: list[list[int]]) -> None:
    """One rosbag2 folder of several MCAP files, file i holding the epochs stamped parts[i]
    (rosbag2's split bags)."""
    import yaml

    path.mkdir()
    files, names = [], []
    for i, stamps in enumerate(parts):
        part = path.parent / f"part{i}"
        with BagWriter(part) as bag:
            bag.add_topic("imu_array/rates", JS)
            for s in stamps:
                bag.write("imu_array/rates", s, bagio.joint_state(s, "f", IDS, np.full(6, s)))
        name = f"{path.name}_{i}.mcap"
        (part / f"part{i}.mcap").rename(path / name)
        meta = yaml.safe_load((part / "metadata.yaml").read_text())
        names.append(name)
        files.append({**meta["rosbag2_bagfile_information"]["files"][0], "path": name})
    info = meta["rosbag2_bagfile_information"]
    info["relative_file_paths"], info["files"] = names, files
    info["message_count"] = sum(len(p) for p in parts)
    info["topics_with_message_count"][0]["message_count"] = info["message_count"]
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))


@pytest.mark.parametrize("layout", ["consecutive", "interleaved"])
def test_a_bag_split_into_files(tmp_path: Path, layout: str) -> None:
    stamps = list(range(1_000, 31_000, 10))
    parts = [stamps[:1500], stamps[1500:]] if layout == "consecutive" else \
        [stamps[::2], stamps[1::2]]
    bag = tmp_path / "split"
    _split_bag(bag, parts)
    want = flat_messages(bag)
    assert [m[0] for m in want] == stamps  # merged in log time order, as rosbag2 reads it
    assert flat_blocks(bag) == want


@pytest.mark.parametrize("indexed", [True, False])
def test_log_times_past_2_63(tmp_path: Path, indexed: bool) -> None:
    """MCAP log times are uint64: those at or past 2**63 are read, not dropped or refused."""
    from handmade_mcap import build, joint_state

    big = 2**63
    path = build(tmp_path / "late.mcap", [[(big - 2 + k, joint_state(1000 + k))
                                           for k in range(5)]], indexed=indexed)
    want = flat_messages(path)
    assert [m[1] for m in want] == [big - 2 + k for k in range(5)]
    assert flat_blocks(path) == want
    theirs, ours = flat_chunks(path)
    assert ours == theirs and len(ours) == 5


def test_a_chunk_listed_twice_in_the_summary(tmp_path: Path) -> None:
    """rosbags merges the two entries of one chunk message by message: so must the chunks."""
    from handmade_mcap import build, joint_state

    path = build(tmp_path / "twice.mcap", [[(5000, joint_state(s)) for s in (1, 3, 9, 2)]],
                 chunk_order=[0, 0])
    want = flat_messages(path)
    assert [m[0] for m in want] == [1, 1, 3, 3, 9, 2, 9, 2]
    assert flat_blocks(path) == want


def test_large_chunks_are_gathered_in_parts(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """A chunk of more messages than GATHER is matched and decoded GATHER at a time (the
    gather's index stays small): the same epochs."""
    from skewed_imu_fdi.io import reader

    bag = tmp_path / "mixed"
    _mixed_bag(bag, np.random.default_rng(4))
    want = flat_messages(bag)
    monkeypatch.setattr(reader, "GATHER", 7)
    blocks = list(bagio.read_rates_blocks(bag))
    assert max(len(b.stamps_ns) for b in blocks) == 7
    assert flat_blocks(bag) == want
