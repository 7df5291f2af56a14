"""One registry of the package's parameter tables (nodes/specs.py): which executable reads
which table, and from that the names each one leaves to the others."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from skewed_imu_fdi.nodes.specs import READS, ROS_PARAMETERS, TABLES, names, read_elsewhere

PACKAGE = Path(__file__).resolve().parents[1] / "skewed_imu_fdi"


@pytest.mark.parametrize("reader", sorted(READS))
def test_a_reader_leaves_to_the_others_what_it_does_not_read(reader: str) -> None:
    own = set(names(*READS[reader]))
    elsewhere = set(read_elsewhere(reader))
    assert not own & elsewhere
    assert own | elsewhere == set(names(*TABLES)) | set(ROS_PARAMETERS)


def test_every_table_has_a_reader() -> None:
    assert {t for tables in READS.values() for t in tables} == set(TABLES)


def test_the_fdi_node_and_replay_read_the_same_engine_parameters() -> None:
    assert set(names(*READS["replay"])) <= set(names(*READS["fdi_node"]))
    assert "window" in read_elsewhere("simulate") and "window" not in read_elsewhere("replay")
    assert "fault_sensors" in read_elsewhere("fdi_node")


def test_no_module_assembles_the_known_names_itself() -> None:
    """Who ignores which names is asked of the registry, never put together from the
    tables by hand (the tables' *_PARAMETERS are for declaring and checking them)."""
    for path in PACKAGE.rglob("*.py"):
        if path.name == "specs.py":
            continue
        text = path.read_text(encoding="utf-8")
        assert not re.search(r"_PARAMETER_NAMES\b", text), path
        assert not re.search(r"known\s*=\s*\[s\.name", text), path
        for call in re.findall(r"unknown_overrides\(self, ([^)]*)\)", text):
            assert call.startswith("read_elsewhere("), (path, call)
