"""Golden outputs (issue 12): what replay writes for every committed bag and every scenario
file, pinned before the redesign, so that a change meant to keep behaviour shows it kept.

For each case: the events JSON, byte for byte, and per output topic the number of messages
and the SHA-256 of their log times and CDR bytes in order (`replay --output OUT
--statistics every_epoch --per-epoch`, the engine epoch by epoch as in fdi_node: fdi/imu,
/diagnostics and fdi/statistics at every epoch; for the half-hour drift scenario,
fdi/statistics with the diagnostics); then replay in blocks, its default, against that
(test_block.py's tolerance). The scenario files are
simulated first (seeded, `simulate`'s writer). A change that alters
behaviour on purpose regenerates them with

    SKEWED_IMU_FDI_UPDATE_GOLDEN=1 python -m pytest test/test_golden.py

and says why in its commit. The bytes are those of one arithmetic: test/conftest.py pins
numpy and OpenBLAS to their AVX2 kernels on every x86-64 machine (AVX-512 ones round the
last bits differently).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader
from test_block import assert_same_outputs, assert_same_summary

from skewed_imu_fdi.cli import replay as replay_cli
from skewed_imu_fdi.cli.simulate import load_scenario, write_scenario_bag

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "test" / "golden"
SCENARIOS = REPO / "config" / "scenarios"
BAGS = sorted(p.name for p in (REPO / "bags").iterdir() if (p / "metadata.yaml").is_file())
CASES = [f"bag/{b}" for b in BAGS] + [f"scenario/{s.stem}" for s in sorted(
    SCENARIOS.glob("*.yaml"))]
#: the same cases with `detector: glr` (issue 13), pinned before its speed-up
GLR_CASES = [f"glr/{c.replace('/', '__')}" for c in CASES]
UPDATE = os.environ.get("SKEWED_IMU_FDI_UPDATE_GOLDEN") == "1"
#: half an hour at 200 Hz: fdi/statistics with the diagnostics only, to keep the suite short
LONG = {"scenario/drift_dodecahedron6"}


def digest(bag: Path) -> dict[str, dict[str, int | str]]:
    out: dict[str, hashlib._Hash] = {}
    counts: dict[str, int] = {}
    with Reader(bag) as r:
        for conn, t, raw in r.messages():
            h = out.setdefault(conn.topic, hashlib.sha256())
            h.update(int(t).to_bytes(8, "little"))
            h.update(len(raw).to_bytes(4, "little"))
            h.update(bytes(raw))
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return {t: {"messages": counts[t], "sha256": h.hexdigest()} for t, h in sorted(out.items())}


def with_detector(params: Path, detector: str, tmp_path: Path) -> Path:
    """A copy of the parameter file `params` with `detector` set in every section."""
    doc = yaml.safe_load(params.read_text())
    for section in doc.values():
        section.setdefault("ros__parameters", {})["detector"] = detector
    out = tmp_path / f"{params.stem}.{detector}.yaml"
    out.write_text(yaml.safe_dump(doc))
    return out


def replay_outputs(case: str, tmp_path: Path, per_epoch: bool = True) -> dict[str, object]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    detector = None
    if case.startswith(("glr/", "glt/")):
        detector, case = case[:3], case[4:].replace("__", "/")
    kind, name = case.split("/")
    params = SCENARIOS / f"{name}.yaml"
    if kind == "bag":
        bag = REPO / "bags" / name
    else:
        bag = tmp_path / "input"
        scenario, _ = load_scenario(params)
        write_scenario_bag(scenario, bag)
    if detector is not None:
        params = with_detector(params, detector, tmp_path)
    events, out = tmp_path / "events.json", tmp_path / "out"
    status = replay_cli.main([str(bag), "--params-file", str(params), "--events", str(events),
                              "--output", str(out), "--statistics",
                              "diagnostics" if case in LONG else "every_epoch", "-q"]
                             + (["--per-epoch"] if per_epoch else []))
    assert status == 0
    return {"events": events.read_text(), "output": digest(out), "bag": out}


@pytest.mark.parametrize("case", CASES + GLR_CASES)
def test_replay_writes_what_it_wrote_before(case: str, tmp_path: Path) -> None:
    got = replay_outputs(case, tmp_path / "epoch")
    path = GOLDEN / f"{case.replace('/', '__')}.json"
    if UPDATE:
        GOLDEN.mkdir(exist_ok=True)
        pinned = {k: v for k, v in got.items() if k != "bag"}
        path.write_text(json.dumps(pinned, indent=1, sort_keys=True) + "\n")
    want = json.loads(path.read_text())
    assert got["events"] == want["events"], f"{case}: the events JSON changed"
    assert got["output"] == want["output"], f"{case}: replay's output bag changed"
    if case.replace("glr/", "").replace("__", "/") in LONG and case in GLR_CASES:
        return  # (the half hour is compared with mvt; glr's quiet runs: test_block.py)
    # replay in blocks (the default) gives the same to rounding (test_block.py)
    block = replay_outputs(case, tmp_path / "block", per_epoch=False)
    assert_same_summary(json.loads(block["events"]), json.loads(got["events"]), case)
    assert_same_outputs(block["bag"], got["bag"], case)


def test_every_golden_file_is_a_case() -> None:
    names = {p.stem for p in GOLDEN.glob("*.json")}
    assert names == {c.replace("/", "__") for c in CASES + GLR_CASES}


@pytest.mark.parametrize("case", ["glt/bag__single_fault_cone5",
                                  "glt/scenario__maneuvering_dodecahedron6"])
def test_block_replay_with_glt_gives_what_per_epoch_replay_gives(case: str,
                                                                 tmp_path: Path) -> None:
    """GLT's quiet stretches go in blocks too (its DFI at every epoch on fdi/statistics)."""
    got = replay_outputs(case, tmp_path / "epoch")
    block = replay_outputs(case, tmp_path / "block", per_epoch=False)
    assert_same_summary(json.loads(block["events"]), json.loads(got["events"]), case)
    assert_same_outputs(block["bag"], got["bag"], case)
