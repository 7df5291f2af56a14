"""config/foxglove/skewed_imu_fdi.json, the Foxglove layout for a bag from `record`: every
panel it places is configured, and every message path in it finds numbers (or texts, for the
state transitions) in what the nodes publish (a bag replayed with --output, its input's
truth, and a fault state)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from skewed_imu_fdi.cli.replay import fdi_config_from_file, replay
from skewed_imu_fdi.cli.simulate import load_scenario, write_scenario_bag
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.io.bags import diagnostic_array, read_messages
from skewed_imu_fdi.outputs.fault_state import fault_state_statuses

REPO = Path(__file__).resolve().parents[1]
LAYOUT = json.loads((REPO / "config" / "foxglove" / "skewed_imu_fdi.json").read_text())
SCENARIO = REPO / "config" / "scenarios" / "double_fault_dodecahedron6.yaml"
TOKEN = re.compile(r'\.(\w+)|\[:\]|\{(\w+)=="([^"]*)"\}')


def evaluate(path: str, messages: dict[str, list[Any]]) -> list[Any]:
    """A Foxglove message path (fields, [:] and {field=="value"} filters) on messages."""
    topic, _, rest = path.partition(".")
    values: list[Any] = list(messages.get(topic.strip("/"), []))
    rest = "." + rest
    pos = 0
    while pos < len(rest):
        m = TOKEN.match(rest, pos)
        assert m, f"cannot read {path!r} at {rest[pos:]!r}"
        if m.group(1):
            values = [getattr(v, m.group(1)) for v in values]
        elif m.group(0) == "[:]":
            values = [x for v in values for x in v]
        else:
            values = [v for v in values if str(getattr(v, m.group(2))) == m.group(3)]
        pos = m.end()
    return values


def panels(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return panels(node["first"]) + panels(node["second"])


@pytest.fixture(scope="module")
def published(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Any]]:
    tmp = tmp_path_factory.mktemp("fox")
    scenario, _ = load_scenario(SCENARIO)
    write_scenario_bag(scenario, tmp / "in")
    config = fdi_config_from_file(SCENARIO)
    replay(tmp / "in", config, output=tmp / "out", statistics="every_epoch")
    out: dict[str, list[Any]] = {}
    for bag in (tmp / "in", tmp / "out"):
        for topic, _, msg in read_messages(bag):
            out.setdefault(topic.strip("/"), []).append(msg)
    engine = FdiEngine(config)
    out["fdi/fault_state"] = [diagnostic_array(1, fault_state_statuses(engine.status(),
                                                                       config))]
    return out


def test_the_layout_places_every_panel_it_configures() -> None:
    placed = panels(LAYOUT["layout"])
    assert sorted(placed) == sorted(LAYOUT["configById"])
    kinds = {p.split("!")[0] for p in placed}
    assert {"Plot", "DiagnosticSummary", "DiagnosticStatusPanel", "StateTransitions"} <= kinds


def test_every_path_finds_values(published: dict[str, list[Any]]) -> None:
    for pid, cfg in LAYOUT["configById"].items():
        for series in cfg.get("paths", []):
            values = evaluate(series["value"], published)
            assert values, f"{pid}: {series['value']} finds nothing"
            if pid.startswith("Plot"):
                numbers = [float(v) for v in values]  # Plot needs numbers
                assert len(numbers) > 100, (pid, series["value"])
        topic = cfg.get("topicToRender")
        if topic:
            assert published[topic.strip("/")], topic
    status = LAYOUT["configById"]["DiagnosticStatusPanel!array"]
    names = {(s.name, s.hardware_id) for a in published["diagnostics"] for s in a.status}
    assert (status["selectedName"], status["selectedHardwareId"]) in names
