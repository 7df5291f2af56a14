"""replay streams its bag (issue 11): memory does not grow with the bag's length, a bag whose
stamps go backwards is sorted in bounded memory, and the results are those of the whole bag
sorted at once. The memory figures themselves come from `bench_memory` (README, Figures)."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.rosbag2 import Reader

from skewed_imu_fdi.cli import replay as replay_cli
from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.io.bags import JOINT_STATE_TYPE, RATES_TOPIC, BagWriter, joint_state, read_rates
from skewed_imu_fdi.tools.bench_memory import write_bag

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "config" / "dodecahedron6.yaml"
SINGLE = REPO / "bags" / "single_fault_dodecahedron6"
SINGLE_PARAMS = REPO / "config" / "scenarios" / "single_fault_dodecahedron6.yaml"


@settings(max_examples=300, derandomize=True, database=None, deadline=None)
@given(stamps=st.lists(st.integers(-3, 12), max_size=60), run=st.integers(1, 9),
       block=st.integers(1, 5))
def test_sorted_by_stamp_is_the_stable_sort(stamps: list[int], run: int, block: int) -> None:
    """Spilled in runs of `run` epochs and blocks of `block`, or not, the order is that of
    Python's stable sort by stamp: equal stamps keep the bag's order."""
    epochs = [(s, [f"n{i}"], np.array([float(i)])) for i, s in enumerate(stamps)]
    got = list(replay_cli.sorted_by_stamp(iter(epochs), run=run, block=block))
    want = sorted(epochs, key=lambda e: e[0])
    assert [(s, n, v.tolist()) for s, n, v in got] == [(s, n, v.tolist()) for s, n, v in want]


def test_the_sort_leaves_no_temporary_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                           ) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    epochs = [(int(s), ["a"], np.zeros(1)) for s in np.random.default_rng(3).integers(0, 99, 500)]
    it = replay_cli.sorted_by_stamp(iter(epochs), run=64, block=8)
    first = [next(it) for _ in range(10)]
    assert [p.name.startswith("replay-sort-") for p in tmp_path.iterdir()] == [True]
    rest = list(it)
    assert len(first) + len(rest) == 500 and not list(tmp_path.iterdir())
    it = replay_cli.sorted_by_stamp(iter(epochs), run=64, block=8)
    next(it)
    it.close()  # a replay that stops early (an error) cleans up too
    assert not list(tmp_path.iterdir())


def hostile_copy(path: Path, change: str) -> Path:
    """The single-fault bag with one epoch stamped 10 s ahead, or with a negative stamp, or
    with 40 pairs of neighbours swapped (seeded)."""
    msgs = list(read_rates(SINGLE))
    stamps = [m.stamp_ns for m in msgs]
    if change == "future":
        stamps[300] += 10 * 10**9
    elif change == "negative":
        stamps[400] = -1
    else:
        for k in np.random.default_rng(7).choice(len(msgs) - 1, 40, replace=False):
            stamps[k], stamps[k + 1] = stamps[k + 1], stamps[k]
    with BagWriter(path) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        for m, s in zip(msgs, stamps, strict=True):
            msg = joint_state(max(s, 0), m.frame_id, m.names, m.velocities)
            if s < 0:
                msg.header.stamp.sec = -1
            bag.write(RATES_TOPIC, m.log_time_ns, msg)
    return path


def replay_to(tmp_path: Path, bag: Path, name: str, params: Path = SINGLE_PARAMS
              ) -> tuple[dict, list[tuple[str, int, bytes]]]:
    events, out = tmp_path / f"{name}.json", tmp_path / name
    assert replay_cli.main([str(bag), "--params-file", str(params), "--events", str(events),
                            "--output", str(out), "--statistics", "every_epoch", "-q"]) == 0
    with Reader(out) as r:
        written = [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]
    return json.loads(events.read_text()), written


@pytest.mark.parametrize("change", ["future", "negative", "swapped"])
def test_stamps_going_back_give_the_same_results_sorted_in_memory_or_spilled(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, change: str
) -> None:
    bag = hostile_copy(tmp_path / "bag", change)
    summary, written = replay_to(tmp_path, bag, "in_memory")
    monkeypatch.setattr(replay_cli, "SORT_RUN", 50)
    monkeypatch.setattr(replay_cli, "SORT_BLOCK", 7)
    assert replay_to(tmp_path, bag, "spilled") == (summary, written)
    assert summary["samples"] == 800 and "gyro_3" in summary["excluded"]
    if change != "swapped":
        assert summary["rejected"]  # the hostile epoch, rejected and counted


def test_replay_reads_the_bag_as_it_goes(monkeypatch: pytest.MonkeyPatch) -> None:
    """A bag in stamp order is read once, a block (a chunk of the bag) at a time, and handed
    to the engine READ_AHEAD epochs at a time at most: read ahead of the engine by a block
    and what is left of the previous one at most."""
    monkeypatch.setattr(replay_cli, "READ_AHEAD", 64)
    reads, steps = [0], [0]
    ahead: list[int] = []
    sizes: list[int] = []
    real_read, real_step = replay_cli.read_rates_blocks, FdiEngine.step_block

    def counting_read(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        for b in real_read(*args, **kwargs):
            for a in range(0, len(b.stamps_ns), 100):  # as if the bag's chunks held 100
                reads[0] += len(b.stamps_ns[a : a + 100])
                yield type(b)(*(x[a : a + 100] if isinstance(x, np.ndarray) else x
                                for x in b))

    def counting_step(self: FdiEngine, stamps, *args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        ahead.append(reads[0] - steps[0])
        sizes.append(len(stamps))
        block = real_step(self, stamps, *args, **kwargs)
        steps[0] += len(block)
        return block

    monkeypatch.setattr(replay_cli, "read_rates_blocks", counting_read)
    monkeypatch.setattr(FdiEngine, "step_block", counting_step)
    config = replay_cli.fdi_config_from_file(SINGLE_PARAMS)
    result = replay_cli.replay(SINGLE, config)
    assert reads[0] == steps[0] == result.summary["samples"] == 800
    assert max(ahead) <= 100 + 64 and max(sizes) == 64


def test_sensor_ids_that_appear_late_are_found_and_ids_that_never_appear_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Past EARLY_CHECK epochs without gyro_6 the FDI stops and only looks for it: found
    later, the bag is replayed whole, as it would be without the early stop; never found,
    the bag is refused in one line and nothing is written."""
    msgs = list(read_rates(SINGLE))
    late = tmp_path / "late"
    with BagWriter(late) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        for i, m in enumerate(msgs):
            keep = len(m.names) if i >= 500 else 5  # gyro_6 from epoch 500 on
            bag.write(RATES_TOPIC, m.log_time_ns, joint_state(
                m.stamp_ns, m.frame_id, m.names[:keep], m.velocities[:keep]))
    want = replay_to(tmp_path, late, "whole")
    monkeypatch.setattr(replay_cli, "EARLY_CHECK", 100)
    assert replay_to(tmp_path, late, "early") == want
    never = tmp_path / "never"
    with BagWriter(never) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        for m in msgs:
            bag.write(RATES_TOPIC, m.log_time_ns, joint_state(
                m.stamp_ns, m.frame_id, m.names[:5], m.velocities[:5]))
    config = replay_cli.fdi_config_from_file(SINGLE_PARAMS)
    with pytest.raises(ConfigError, match="never in the bag: gyro_6"):
        replay_cli.replay(never, config, output=tmp_path / "refused")
    assert not (tmp_path / "refused").exists() and not list(tmp_path.glob(".refused*"))


def test_the_memory_benchmark_bags_are_what_they_say(tmp_path: Path) -> None:
    """bench_memory's raw-CDR writer: healthy six-gyro epochs 1 ms apart, and in the
    'unsorted' bag one epoch stamped 10 s ahead, which replay rejects and counts."""
    write_bag(tmp_path / "sorted", 3000, unsorted=False)
    write_bag(tmp_path / "unsorted", 3000, unsorted=True)
    stamps = [m.stamp_ns for m in read_rates(tmp_path / "sorted")]
    assert np.all(np.diff(stamps) == 1_000_000) and len(stamps) == 3000
    config = replay_cli.fdi_config_from_file(PARAMS)
    healthy = replay_cli.replay(tmp_path / "sorted", config).summary
    assert healthy["events"] == [] and not healthy["rejected"]
    jumped = replay_cli.replay(tmp_path / "unsorted", config).summary
    assert jumped["events"] == [] and sum(jumped["rejected"].values()) == 1
    shutil.rmtree(tmp_path / "sorted")
