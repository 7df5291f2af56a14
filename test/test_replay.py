"""replay: the committed bags give their expected events; bad input gives one clear line."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from skewed_imu_fdi.cli import replay as replay_cli
from skewed_imu_fdi.cli import simulate as simulate_cli
from skewed_imu_fdi.io.bags import read_messages, read_rates

REPO = Path(__file__).resolve().parents[1]
BAGS = sorted(p.name for p in (REPO / "bags").iterdir() if (p / "metadata.yaml").is_file())


def _replay(tmp_path: Path, bag: Path, params: Path, *extra: str) -> tuple[dict, Path]:
    events = tmp_path / "events.json"
    out = tmp_path / "out"
    assert replay_cli.main([str(bag), "--params-file", str(params), "--events", str(events),
                            "--output", str(out), "-q", *extra]) == 0
    return json.loads(events.read_text()), out


def test_every_committed_bag_has_an_expectation() -> None:
    assert len(BAGS) >= 4
    for name in BAGS:
        assert (REPO / "bags" / f"{name}.expected.json").is_file(), name


@pytest.mark.parametrize("name", BAGS)
def test_replaying_each_bag_gives_its_expected_events(tmp_path: Path, name: str) -> None:
    exp = json.loads((REPO / "bags" / f"{name}.expected.json").read_text())
    got, out = _replay(tmp_path, REPO / "bags" / name, REPO / exp["scenario"])
    assert [e["kind"] for e in got["events"]] == exp["kinds"]
    iso = [e for e in got["events"] if e["kind"] == "isolated"]
    assert len(iso) == len(exp["isolated"])
    for g, e in zip(iso, exp["isolated"], strict=True):
        assert g["sensors"] == e["sensors"]
        assert e["not_before"] <= g["stamp"] <= e["not_after"]
    assert got["excluded"] == exp["excluded"]
    truth = json.loads((REPO / "bags" / f"{name}.truth.json").read_text())
    epochs = int(round(truth["duration"] * truth["rate_hz"]))
    assert got["samples"] == epochs
    assert got["sensor_ids"] == truth["sensor_ids"]
    if "calibrated_by" in exp:  # a scenario with sensor errors: the compensation filter ran
        assert got["compensation"] and not got["calibrating"]
        assert got["calibrated"]["stamp"] <= exp["calibrated_by"]
    else:
        assert not got["compensation"]

    # the output bag holds what fdi_node publishes
    imu = [m for _, _, m in read_messages(out, "fdi/imu")]
    diags = [m for _, _, m in read_messages(out, "/diagnostics")]
    # a rate at every epoch but those of a detection whose suspects leave no 3-D set
    withheld = epochs - len(imu)
    if exp["kinds"]:
        first = got["events"][0]["sample"]
        last = max(e["sample"] for e in got["events"])
        assert withheld <= last - first + 1
    else:
        assert withheld == 0
    assert all(m.orientation_covariance[0] == -1 and m.linear_acceleration_covariance[0] == -1
               for m in imu)
    # 10 Hz of stamp time, plus one per event
    assert abs(len(diags) - (10 * truth["duration"] + len(got["events"]))) <= 2
    last = {s.hardware_id: s for s in diags[-1].status}
    for sid in got["sensor_ids"]:
        assert last[sid].level == (2 if sid in exp["excluded"] else 0)
        assert last[sid].name == f"fdi_node: {sid}"


def test_replay_is_deterministic_bit_for_bit(tmp_path: Path) -> None:
    bag = REPO / "bags" / "double_fault_dodecahedron6"
    params = REPO / "config" / "scenarios" / "double_fault_dodecahedron6.yaml"
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    ea, oa = _replay(tmp_path / "a", bag, params)
    eb, ob = _replay(tmp_path / "b", bag, params)
    assert ea == eb
    assert (oa / "out.mcap").read_bytes() == (ob / "out.mcap").read_bytes()


def test_replay_of_a_bare_mcap_file(tmp_path: Path) -> None:
    bag = REPO / "bags" / "single_fault_cone5"
    mcap = next(bag.glob("*.mcap"))
    got, _ = _replay(tmp_path, mcap, REPO / "config" / "scenarios" / "single_fault_cone5.yaml")
    assert got["excluded"] == ["gyro_2"]


@pytest.mark.parametrize("name", BAGS)
def test_simulate_still_writes_the_committed_bag(tmp_path: Path, name: str) -> None:
    exp = json.loads((REPO / "bags" / f"{name}.expected.json").read_text())
    out = tmp_path / name
    assert simulate_cli.main(["--params-file", str(REPO / exp["scenario"]),
                              "--output", str(out)]) == 0
    fresh = list(read_rates(out))
    committed = list(read_rates(REPO / "bags" / name))
    assert len(fresh) == len(committed)
    for a, b in zip(fresh, committed, strict=True):
        assert (a.stamp_ns, a.names) == (b.stamp_ns, b.names)
        np.testing.assert_array_equal(a.velocities, b.velocities)


def _params(tmp_path: Path, **override: object) -> Path:
    import yaml

    base = yaml.safe_load((REPO / "config" / "dodecahedron6.yaml").read_text())
    base["/**"]["ros__parameters"].update(override)
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump(base))
    return p


def _fails(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    with pytest.raises(SystemExit) as exc:
        replay_cli.main(argv)
    assert exc.value.code != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert needle in err, err


def test_unreadable_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(1).bytes(5000))
    _fails(capsys, [str(junk), "--params-file", str(_params(tmp_path))], "junk.mcap")
    _fails(capsys, [str(tmp_path / "nope"), "--params-file", str(_params(tmp_path))], "not found")


def test_missing_topic_in_a_real_rosbag2_bag(tmp_path: Path, real_bags: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    talker = real_bags / "rosbag2_mcap" / "talker"
    _fails(capsys, [str(talker), "--params-file", str(_params(tmp_path))],
           "topic /imu_array/rates not in bag")


def test_names_that_do_not_match_sensor_ids(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    params = _params(tmp_path, sensor_ids=[f"g{i}" for i in range(6)])
    _fails(capsys, [str(REPO / "bags" / "healthy_dodecahedron6"), "--params-file", str(params)],
           "readings do not match sensor_ids")


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ({"noise_stddev": "loud"}, "parameter 'noise_stddev' must be a number"),
        ({"window": 0}, "parameter 'window' is 0, must be >= 1"),
        ({"detector": "magic"}, "expected one of: mvt, glt"),
        ({"sensor_axes": [1.0, 0.0, 0.0] * 6}, "fewer than 3 dimensions"),
        ({"noise_stddev": None, "sensor_ids": None}, "parameter 'sensor_ids' is required"),
    ],
)
def test_bad_parameters(tmp_path: Path, capsys: pytest.CaptureFixture[str], override: dict,
                        needle: str) -> None:
    params = _params(tmp_path, **override)
    _fails(capsys, [str(REPO / "bags" / "healthy_dodecahedron6"), "--params-file", str(params)],
           needle)


def test_installed_replay_executable(tmp_path: Path) -> None:
    exe = REPO / "install" / "skewed_imu_fdi" / "lib" / "skewed_imu_fdi" / "replay"
    if not exe.exists():
        pytest.skip("not built: run ./run setup")
    # what `source install/setup.bash` gives the executable
    site = next((REPO / "install" / "skewed_imu_fdi" / "lib").glob("python3*/site-packages"))
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    bag = tmp_path / "bag"
    shutil.copytree(REPO / "bags" / "single_fault_dodecahedron6", bag)
    done = subprocess.run(
        [str(exe), str(bag), "--params-file",
         str(REPO / "config" / "scenarios" / "single_fault_dodecahedron6.yaml"),
         "--events", str(tmp_path / "e.json")],
        capture_output=True, text=True, env=env, timeout=120, check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "isolated   gyro_3" in done.stdout
    assert json.loads((tmp_path / "e.json").read_text())["excluded"] == ["gyro_3"]
    bad = subprocess.run([str(exe), str(bag)], capture_output=True, text=True, env=env,
                         timeout=60, check=False)
    assert bad.returncode != 0 and "--params-file" in bad.stderr


def test_fdi_imu_carries_the_configured_body_frame(tmp_path: Path) -> None:
    """frame_id names the body frame (REP 103/145): fdi/imu carries it, and the array's
    status's hardware id is it, whatever the input's header says."""
    import dataclasses

    config = replay_cli.fdi_config_from_file(REPO / "config" / "dodecahedron6.yaml")
    config = dataclasses.replace(config, frame_id="base_link")
    replay_cli.replay(REPO / "bags" / "healthy_dodecahedron6", config, output=tmp_path / "o")
    frames = {m.header.frame_id for t, _, m in read_messages(tmp_path / "o")
              if t.endswith("fdi/imu")}
    assert frames == {"base_link"}
    hw = {s.hardware_id for t, _, m in read_messages(tmp_path / "o")
          if t.endswith("diagnostics") for s in m.status if s.name == "fdi_node: array"}
    assert hw == {"base_link"}
    inputs = {m.frame_id for m in read_rates(REPO / "bags" / "healthy_dodecahedron6")}
    assert inputs == {"imu_array"}
