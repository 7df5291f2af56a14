"""Golden outputs: what replay writes for every committed bag and every scenario file, so
that a change meant to keep behaviour shows it kept.

For each case, replay epoch by epoch as fdi_node runs (`replay --output OUT --statistics
every_epoch --per-epoch`: fdi/imu, /diagnostics and fdi/statistics at every epoch; for the
half-hour drift scenario fdi/statistics with the diagnostics), reduced by
`golden_values.fingerprint`: the events, states, modes, exclusions, the calibration sample,
every topic's message count, log times and every non-float field exact; the floats
(rates, covariances, statistics, the rest) compared within `golden_values`' tolerances,
on a sample of messages and, for the rates, on their sums over every message. A case in
which some statistic lies within the statistics' tolerance of its threshold is flagged
(a GoldenNearThreshold warning). Then replay in blocks, its default, against the same run
(test_block.py's comparison, the same tolerances). The scenario files are simulated first
(seeded, `simulate`'s writer). A change that alters behaviour on purpose regenerates them
with

    SKEWED_IMU_FDI_UPDATE_GOLDEN=1 python -m pytest test/test_golden.py

and says why in its commit.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import pytest
import yaml
from golden_values import _close as g_close
from golden_values import differences, fingerprint, near_thresholds
from test_block import assert_same_outputs, assert_same_summary

from skewed_imu_fdi.cli import replay as replay_cli
from skewed_imu_fdi.cli.simulate import load_scenario, write_scenario_bag

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "test" / "golden"
SCENARIOS = REPO / "config" / "scenarios"
BAGS = sorted(p.name for p in (REPO / "bags").iterdir() if (p / "metadata.yaml").is_file())
CASES = [f"bag/{b}" for b in BAGS] + [f"scenario/{s.stem}" for s in sorted(
    SCENARIOS.glob("*.yaml"))]
#: the same cases with `detector: glr`
GLR_CASES = [f"glr/{c.replace('/', '__')}" for c in CASES]
UPDATE = os.environ.get("SKEWED_IMU_FDI_UPDATE_GOLDEN") == "1"
#: half an hour at 200 Hz: fdi/statistics with the diagnostics only, to keep the suite short
LONG = {"scenario/drift_dodecahedron6"}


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
    return {"events": events.read_text(), "bag": out}


class GoldenNearThreshold(UserWarning):
    """A golden case decides, at some epoch, on a statistic within rounding of its
    threshold: that decision may change with the arithmetic."""


@pytest.mark.parametrize("case", CASES + GLR_CASES)
def test_replay_writes_what_it_wrote_before(case: str, tmp_path: Path) -> None:
    got = replay_outputs(case, tmp_path / "epoch")
    fp = fingerprint(got["bag"], got["events"])
    path = GOLDEN / f"{case.replace('/', '__')}.json"
    if UPDATE:
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(json.dumps(fp, sort_keys=True, separators=(",", ":")) + "\n")
    problems = differences(fp, json.loads(path.read_text()))
    assert not problems, f"{case}: " + "; ".join(problems)
    for near in near_thresholds(fp):
        warnings.warn(GoldenNearThreshold(f"{case}: {near}"), stacklevel=1)
    if case.replace("glr/", "").replace("__", "/") in LONG and case in GLR_CASES:
        return  # (the half hour is compared with mvt; glr's quiet runs: test_block.py)
    # replay in blocks (the default) gives the same within the tolerances (test_block.py)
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


def test_the_comparison_holds_within_the_tolerances_and_fails_beyond(tmp_path: Path) -> None:
    got = replay_outputs("bag/single_fault_cone5", tmp_path)
    fp = fingerprint(got["bag"], got["events"])
    want = json.loads(json.dumps(fp))

    def changed(edit: object) -> list[str]:
        other = json.loads(json.dumps(fp))
        edit(other)  # type: ignore[operator]
        return differences(other, want)

    imu, stats = "/fdi/imu", "/fdi/statistics"
    assert differences(fp, want) == []
    kinds = fp["topics"][stats]["kinds"]
    i, j = next((i, k.index("s")) for i, k in enumerate(kinds) if "s" in k)
    within = {
        "a rate by 1e-10 of its scale": lambda d: d["topics"][imu]["values"][0].__setitem__(
            0, d["topics"][imu]["values"][0][0] + 1e-10 * d["topics"][imu]["scale"]),
        "a statistic by 5e-6": lambda d: d["topics"][stats]["values"][i].__setitem__(
            j, repr(float(d["topics"][stats]["values"][i][j]) + 5e-6)),
    }
    beyond = {
        "a rate by 1e-8 of its scale": lambda d: d["topics"][imu]["values"][0].__setitem__(
            0, d["topics"][imu]["values"][0][0] + 1e-8 * d["topics"][imu]["scale"]),
        "a statistic by 1e-4": lambda d: d["topics"][stats]["values"][i].__setitem__(
            j, repr(float(d["topics"][stats]["values"][i][j]) + 1e-4)),
        "a message count": lambda d: d["topics"][imu].__setitem__("messages", 1),
        "an event": lambda d: d["events"]["events"].pop(),
        "the rates' sums": lambda d: d["topics"][imu]["sums"].__setitem__(0, 1.0),
    }
    assert g_close("7.60657", "7.60658", "v") and not g_close("7.60657", "7.60659", "v")
    for what, edit in within.items():
        assert changed(edit) == [], what
    for what, edit in beyond.items():
        assert changed(edit), what
    near = json.loads(json.dumps(fp))
    near["topics"][stats]["closest_to_threshold"] = {"margin": 1e-6, "message": 7}
    assert near_thresholds(near) and not near_thresholds(fp)
