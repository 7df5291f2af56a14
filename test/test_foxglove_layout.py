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

from skewed_imu_fdi.cli.foxglove_layout import main
from skewed_imu_fdi.cli.replay import fdi_config_from_file, imu_array_from_file, replay
from skewed_imu_fdi.cli.simulate import load_scenario, write_scenario_bag
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.io.bags import diagnostic_array, read_messages
from skewed_imu_fdi.outputs.fault_state import fault_state_statuses
from skewed_imu_fdi.outputs.foxglove import layout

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


def publish(scenario_file: Path, tmp: Path, namespace: str = "") -> dict[str, list[Any]]:
    """What the nodes publish for a scenario: its input bag, replay's output (the statuses
    named as fdi_node names them in `namespace`), its fault state; topics under the
    namespace but /diagnostics."""
    scenario, _ = load_scenario(scenario_file)
    write_scenario_bag(scenario, tmp / "in")
    config = fdi_config_from_file(scenario_file)
    ns = namespace.strip("/")
    replay(tmp / "in", config, output=tmp / "out", statistics="every_epoch",
           node_name=f"/{ns}/fdi_node" if ns else "fdi_node",
           imu_array=imu_array_from_file(scenario_file))
    out: dict[str, list[Any]] = {}
    for bag in (tmp / "in", tmp / "out"):
        for topic, _, msg in read_messages(bag):
            t = topic.strip("/")
            out.setdefault(t if t == "diagnostics" or not ns else f"{ns}/{t}", []).append(msg)
    engine = FdiEngine(config)
    out[f"{ns}/fdi/fault_state" if ns else "fdi/fault_state"] = [
        diagnostic_array(1, fault_state_statuses(engine.status(), config))]
    return out


@pytest.fixture(scope="module")
def published(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Any]]:
    return publish(SCENARIO, tmp_path_factory.mktemp("fox"))


def test_the_layout_places_every_panel_it_configures() -> None:
    placed = panels(LAYOUT["layout"])
    assert sorted(placed) == sorted(LAYOUT["configById"])
    kinds = {p.split("!")[0] for p in placed}
    assert {"Plot", "DiagnosticSummary", "DiagnosticStatusPanel", "StateTransitions"} <= kinds


def assert_paths_find_values(lay: dict[str, Any], published: dict[str, list[Any]],
                             check_array_status: bool = True) -> None:
    for pid, cfg in lay["configById"].items():
        for series in cfg.get("paths", []):
            values = evaluate(series["value"], published)
            assert values, f"{pid}: {series['value']} finds nothing"
            if pid.startswith("Plot"):
                # Plot needs numbers; '' (a test the mode does not run) is a gap in the line
                numbers = [float(v) for v in values if v != ""]
                assert len(numbers) > 100, (pid, series["value"])
        topic = cfg.get("topicToRender")
        if topic:
            assert published[topic.strip("/")], topic
    if check_array_status:
        status = lay["configById"]["DiagnosticStatusPanel!array"]
        names = {(s.name, s.hardware_id) for a in published["diagnostics"] for s in a.status}
        assert (status["selectedName"], status["selectedHardwareId"]) in names


def test_every_path_finds_values(published: dict[str, list[Any]]) -> None:
    assert_paths_find_values(LAYOUT, published)


def test_the_committed_layout_is_the_generators_for_the_dodecahedron(tmp_path: Path) -> None:
    config = fdi_config_from_file(REPO / "config" / "dodecahedron6.yaml")
    assert layout(config) == LAYOUT
    assert main([str(REPO / "config" / "dodecahedron6.yaml"), "--out",
                 str(tmp_path / "l.json")]) == 0
    assert json.loads((tmp_path / "l.json").read_text()) == LAYOUT


def test_each_hypothesis_has_its_statistic_and_its_own_threshold() -> None:
    config = fdi_config_from_file(SCENARIO)
    bank = FdiEngine(config).bank
    lay = layout(config)
    paths = [s["value"] for k in ("Plot!isolation", "Plot!isolation_more")
             for s in lay["configById"][k]["paths"]]
    tested = [h for h in bank.hypotheses if h]
    assert len(tested) == 6 + 15  # leave-one-out and leave-two-out
    assert len(paths) == 2 * len(tested)
    for key in ("statistic", "threshold"):
        assert sum(f'{{key=="{key}"}}' in p for p in paths) == len(tested)


def test_a_layout_for_three_imus_shows_their_axes_and_groups(tmp_path: Path) -> None:
    """The IMU scenario's layout: nine axes, the group hypotheses, the groups' states."""
    scenario = REPO / "config" / "scenarios" / "imus3_left_fails.yaml"
    lay = layout(fdi_config_from_file(scenario))
    rows = [p["value"] for p in lay["configById"]["StateTransitions!events"]["paths"]]
    assert any('{name=="group:left"}' in r for r in rows)
    assert any('{name=="left/x"}' in r for r in rows)
    assert_paths_find_values(lay, publish(scenario, tmp_path))


def test_a_namespaced_layout_reads_a_namespaced_fdi_node(tmp_path: Path) -> None:
    """In /robot1 the topics are /robot1/fdi/..., the statuses '/robot1/fdi_node: ...'
    (the hardware ids, which replay does not qualify, are not checked here; fdi_node's are
    in test_namespaces)."""
    lay = layout(fdi_config_from_file(SCENARIO), "/robot1")
    assert lay["configById"]["Plot!rate"]["paths"][0]["value"].startswith("/robot1/fdi/imu.")
    assert lay["configById"]["DiagnosticStatusPanel!array"]["selectedHardwareId"] == \
        "robot1/imu_array"
    assert_paths_find_values(lay, publish(SCENARIO, tmp_path, "/robot1"),
                             check_array_status=False)


def test_a_bad_parameter_file_ends_in_one_line(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("fdi_node:\n  ros__parameters:\n    sensor_ids: [a, b]\n")
    assert main([str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("foxglove: error:")
