"""io/mcap_fast.py: the same messages in the same order as rosbags' own reader, on every
committed bag, on bags of other writers, with compressed chunks, chunks of several topics,
several files, and chunks it must hand back to rosbags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2 import storage_mcap as sm
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from skewed_imu_fdi.io import mcap_fast
from skewed_imu_fdi.io.bags import TYPESTORE
from skewed_imu_fdi.io.mcap_fast import fast_messages

REPO = Path(__file__).resolve().parents[1]
BAGS = sorted(p for p in (REPO / "bags").iterdir() if (p / "metadata.yaml").is_file()) + \
    sorted(p.parent for p in (REPO / "bags" / "real" / "rosbag2_mcap").glob("*/metadata.yaml"))


def both(path: Path, topics: set[str] | None = None) -> tuple[list, list]:
    with Reader(path) as r:
        conns = [c for c in r.connections if topics is None or c.topic in topics]
        theirs = [(c.id, t, bytes(d)) for c, t, d in r.messages(connections=conns)]
        ours = [(c.id, t, bytes(d)) for c, t, d in fast_messages(r, conns)]
    return theirs, ours


@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_the_same_messages_in_the_same_order_as_rosbags(bag: Path) -> None:
    theirs, ours = both(bag)
    # (rosbags maps none of the talker folder's connections back: nothing, both ways)
    assert ours == theirs and (theirs or bag.name == "talker")
    with Reader(bag) as r:
        first = {r.connections[0].topic}
    theirs, ours = both(bag, first)
    assert ours == theirs
    mcap = next(bag.glob("*.mcap"), None)
    if mcap is not None:  # the bare file too
        theirs, ours = both(mcap)
        assert theirs and ours == theirs


def _write(path: Path, compression: bool, rng: np.random.Generator) -> None:
    """Two topics interleaved, out of log-time order now and then, over about 3 MB (rosbags
    closes a chunk at 1 MB: several chunks, overlapping in time)."""
    string = TYPESTORE.types["std_msgs/msg/String"]
    header = TYPESTORE.types["std_msgs/msg/Header"]
    stamp = TYPESTORE.types["builtin_interfaces/msg/Time"]
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression:  # zstd chunks inside the MCAP file
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer as w:
        a = w.add_connection("/a", "std_msgs/msg/String", typestore=TYPESTORE)
        b = w.add_connection("/b", "std_msgs/msg/Header", typestore=TYPESTORE)
        t = 1_000
        for i in range(3000):
            t += int(rng.integers(-3, 10))  # some steps back: the chunks overlap in time
            if i % 3:
                data = TYPESTORE.serialize_cdr(string(data="x" * int(rng.integers(0, 1500))),
                                               "std_msgs/msg/String")
                w.write(a, max(t, 0), data)
            else:
                data = TYPESTORE.serialize_cdr(header(stamp=stamp(sec=i, nanosec=7),
                                                      frame_id="f"), "std_msgs/msg/Header")
                w.write(b, max(t, 0), data)


@pytest.mark.parametrize("compression", [False, True])
def test_interleaved_topics_overlapping_chunks_and_compression(tmp_path: Path,
                                                               compression: bool) -> None:
    bag = tmp_path / "bag"
    _write(bag, compression, np.random.default_rng(3))
    with Reader(bag) as r:
        chunks = r.storage.storages[0].chunks
        assert len(chunks) >= 2 and chunks[0].compression == ("zstd" if compression else "")
    for topics in (None, {"/a"}, {"/b"}):
        theirs, ours = both(bag, topics)
        assert len(theirs) > 900 and ours == theirs


def test_a_chunk_that_does_not_parse_goes_back_to_rosbags(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    bag = tmp_path / "bag"
    _write(bag, False, np.random.default_rng(4))
    handed_back = []
    real = sm.msgsrc

    def counting(*args: object) -> object:
        handed_back.append(args[0])
        return real(*args)

    def refusing(*args: object, **kwargs: object) -> tuple:
        raise ValueError("not for us")

    monkeypatch.setattr(sm, "msgsrc", counting)
    monkeypatch.setattr(mcap_fast, "_MESSAGE", type("M", (), {"unpack_from": refusing}))
    theirs, ours = both(bag)
    assert handed_back and ours == theirs
