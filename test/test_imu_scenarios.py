"""Scenarios of ordinary 3-axis IMUs (simulate, simulator_node): three IMUs at 200, 250 and
400 Hz with stamp jitter and lost samples, recorded as their drivers publish them and
replayed through the adapter's pairing; each fault kind on each IMU, and on one axis."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter
from ros_helpers import Observer, isolated_context, spin_until

from skewed_imu_fdi.cli.replay import fdi_config_from_file, imu_array_from_file, replay
from skewed_imu_fdi.cli.simulate import load_scenario, write_scenario_bag
from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.io.bags import read_messages
from skewed_imu_fdi.io.params import load_parameter_file
from skewed_imu_fdi.nodes.common import make_executor
from skewed_imu_fdi.nodes.fdi_node import FdiNode
from skewed_imu_fdi.nodes.imu_array_adapter import ImuArrayAdapter
from skewed_imu_fdi.nodes.simulator_node import SimulatorNode
from skewed_imu_fdi.sim.scenario import Scenario

SCENARIO = Path(__file__).resolve().parents[1] / "config" / "scenarios" / \
    "imus3_left_fails.yaml"
BASE = load_parameter_file(SCENARIO)
SIGMA = BASE["noise_stddev"]
T0 = BASE["start_time"]


def scenario_file(tmp_path: Path, **changes: object) -> Path:
    p = tmp_path / "imus.yaml"
    p.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**BASE, **changes}}}))
    return p


def faults(imu: str, kind: str, axes: str = "xyz") -> dict[str, list]:
    mag = 20 * SIGMA if kind == "bias" else 0.0
    return {"fault_sensors": [f"{imu}/{a}" for a in axes], "fault_kinds": [kind] * len(axes),
            "fault_starts": [2.0] * len(axes), "fault_magnitudes": [mag] * len(axes)}


def simulate_and_replay(path: Path, tmp_path: Path):  # noqa: ANN201
    scenario, _ = load_scenario(path)
    bag = tmp_path / "bag"
    write_scenario_bag(scenario, bag)
    result = replay(bag, fdi_config_from_file(path), keep_rates=True,
                    imu_array=imu_array_from_file(path))
    sim = scenario.run()
    truth = dict(zip(scenario.stamps_ns(sim.t).tolist(), sim.truth, strict=True))
    return result, truth, bag


def published_rates(bag: Path, path: Path, tmp_path: Path
                    ) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(stamp, rate, covariance) of each fdi/imu replay writes for the recording."""
    replay(bag, fdi_config_from_file(path), output=tmp_path / "out",
           imu_array=imu_array_from_file(path))
    return [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
             np.array([m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]),
             np.array(m.angular_velocity_covariance).reshape(3, 3))
            for topic, _, m in read_messages(tmp_path / "out") if topic.endswith("fdi/imu")]


def test_the_bag_holds_what_the_drivers_publish(tmp_path: Path) -> None:
    _, _, bag = simulate_and_replay(SCENARIO, tmp_path)
    counts: dict[str, int] = {}
    stamps: dict[str, list[int]] = {}
    for topic, _, msg in read_messages(bag):
        counts[topic] = counts.get(topic, 0) + 1
        if topic.startswith("imu/") or topic.startswith("/imu/"):
            stamps.setdefault(topic, []).append(
                msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            assert msg.header.frame_id in ("front", "left", "right")
    assert "imu_array/rates" not in counts and "/imu_array/rates" not in counts
    by_rate = sorted(len(v) for v in stamps.values())
    # 4 s at 200, 250 and 400 Hz, 1 % lost
    assert [round(n / 4.0, -1) for n in by_rate] == [200.0, 250.0, 400.0]
    for v in stamps.values():
        d = np.diff(v)
        assert np.all(d > 0) and np.std(d[d < 1.5 * np.median(d)]) > 1e4  # jittered


@pytest.mark.parametrize("imu", ["front", "left", "right"])
@pytest.mark.parametrize("kind", ["bias", "stuck", "dead"])
def test_a_failed_imu_is_isolated_from_its_recording(tmp_path: Path, imu: str,
                                                     kind: str) -> None:
    path = scenario_file(tmp_path, **faults(imu, kind))
    result, truth, bag = simulate_and_replay(path, tmp_path)
    events = result.summary["events"]
    assert events and all(e["stamp"] >= T0 + 2.0 for e in events)
    assert sorted(result.summary["excluded"]) == [f"{imu}/{a}" for a in "xyz"]
    # the rate, before the fault and once the IMU is out, within the covariance fdi/imu
    # carries (the jittered, interpolated IMUs' included)
    out = max(e["stamp"] for e in events if e["kind"] == "isolated")
    d2 = {"before": [], "after": []}
    for stamp, rate, cov in published_rates(bag, path, tmp_path):
        if stamp not in truth:
            continue
        e = rate - truth[stamp]
        if stamp / 1e9 < T0 + 2.0:
            d2["before"].append(float(e @ np.linalg.solve(cov, e)))
        elif stamp / 1e9 > out + 0.1:
            d2["after"].append(float(e @ np.linalg.solve(cov, e)))
    for part, values in d2.items():
        assert len(values) > 100, part
        # χ² with 3 dof: its mean, and no epoch beyond its 1e-6 quantile (30.7)
        assert 1.5 < np.mean(values) < 4.5 and max(values) < 30.7, (part, np.mean(values),
                                                                     max(values))


@pytest.mark.parametrize("imu", ["front", "left", "right"])
@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_one_failed_axis_is_excluded_alone(tmp_path: Path, imu: str, axis: str) -> None:
    result, _, _ = simulate_and_replay(
        scenario_file(tmp_path, **faults(imu, "bias", axes=axis)), tmp_path)
    assert result.summary["excluded"] == [f"{imu}/{axis}"]
    assert all(e["stamp"] >= T0 + 2.0 for e in result.summary["events"])


def test_two_imus_detect_and_do_not_guess(tmp_path: Path) -> None:
    two = {k: BASE[k][:6] for k in ("sensor_ids", "sensor_groups")}
    two["sensor_axes"] = BASE["sensor_axes"][:18]
    path = scenario_file(tmp_path, **two, imu_names=["front", "left"],
                         imu_orientations=BASE["imu_orientations"][:8],
                         imu_topics=BASE["imu_topics"][:2], imu_rates=[200.0, 250.0],
                         **faults("left", "bias"))
    result, _, _ = simulate_and_replay(path, tmp_path)
    kinds = {e["kind"] for e in result.summary["events"]}
    assert "detected" in kinds and "isolated" not in kinds
    assert result.summary["excluded"] == []


def test_a_healthy_recording_stays_quiet(tmp_path: Path) -> None:
    path = scenario_file(tmp_path, fault_sensors=[], fault_kinds=[], fault_starts=[],
                         fault_magnitudes=[], duration=6.0)
    result, _, _ = simulate_and_replay(path, tmp_path)
    assert result.summary["events"] == []


@pytest.mark.parametrize(("change", "message"), [
    ({"imu_rates": [200.0, 300.0, 400.0]}, "does not divide rate_hz"),
    ({"imu_rates": [200.0, 400.0]}, "2 rates for 3"),
    ({"imu_names": ["front", "right", "left"]}, "must be the IMUs' channels"),
])
def test_bad_imu_scenarios_are_refused(tmp_path: Path, change: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_scenario(scenario_file(tmp_path, **change))


def test_a_bag_without_the_imu_topics_is_refused(tmp_path: Path) -> None:
    from skewed_imu_fdi.io.bags import BagError

    _, _, bag = simulate_and_replay(SCENARIO, tmp_path)
    path = scenario_file(tmp_path, imu_topics=["imu/front/data", "imu/left/data", "imu/x"])
    with pytest.raises(BagError, match="imu/x not in bag"):
        replay(bag, fdi_config_from_file(path), imu_array=imu_array_from_file(path))


def test_live_simulator_adapter_and_fdi_node(ros_domain_id: int) -> None:
    """simulator_node publishes the three IMUs as their drivers would, live; the adapter
    pairs them; fdi_node isolates 'left' — all from the one scenario file."""
    values = load_parameter_file(SCENARIO)
    params = [Parameter(k, value=v) for k, v in values.items()]
    scenario, _ = Scenario.from_parameters(values, ignore=tuple(values))
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=params)
        adapter = ImuArrayAdapter(context=ctx, parameter_overrides=params)
        observer = Observer(ctx)
        sim = SimulatorNode(context=ctx, parameter_overrides=params + [
            Parameter("wait_for_subscribers", value=1),
            Parameter("wait_for_sim_topics", value=False)])
        # the nodes' own executor: messages taken in their order of arrival (the
        # SingleThreadedExecutor takes one per topic in turn, and the 400 Hz IMU's queue
        # falls behind the others' in one loaded process)
        executor = make_executor("events", ctx)
        nodes = (fdi, adapter, observer, sim)
        for node in nodes:
            executor.add_node(node)
        try:
            spin_until(executor, lambda: sim.done.is_set(), 30.0, "the live run")
            spin_until(executor, lambda: fdi.received >= adapter.published > 700, 10.0,
                       "the adapter's epochs at fdi_node")
        finally:
            sim.finish()
            for node in nodes:
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
    assert scenario.imus is not None
    isolated = [e.sensors for e in fdi.engine.events if e.kind == "isolated"]
    assert isolated == [("left/x", "left/y", "left/z")], (
        fdi.engine.exclusion_log, [(i.received, i.dropped_backwards, i.dropped_jumps,
                                    i.epochs_missing) for i in adapter.sync.imus])
    assert all(e.stamp_ns >= sim.start_ns + 1.9e9 for e in fdi.engine.events)
    assert observer.rates  # the rate kept coming


def test_each_imu_has_its_own_jitter_and_dropout(tmp_path: Path) -> None:
    """imu_stamp_jitter and imu_dropout per IMU: 'front' clean, 'left' jittered, 'right'
    losing a fifth of its samples."""
    path = scenario_file(tmp_path, imu_stamp_jitter=[0.0, 5e-4, 0.0],
                         imu_dropout=[0.0, 0.0, 0.2])
    scenario, _ = load_scenario(path)
    write_scenario_bag(scenario, tmp_path / "bag")
    stamps: dict[str, list[int]] = {}
    for topic, _, msg in read_messages(tmp_path / "bag"):
        if "imu/" in topic:
            stamps.setdefault(msg.header.frame_id, []).append(
                msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    d = {k: np.diff(v) for k, v in stamps.items()}
    assert np.all(d["front"] == 5_000_000)  # 200 Hz, exact, none lost
    assert np.std(d["left"]) > 1e5 and len(stamps["left"]) == 4 * 250
    assert 0.7 * 4 * 400 < len(stamps["right"]) < 0.9 * 4 * 400
    assert np.all(d["right"] % 2_500_000 == 0)  # on its 400 Hz grid: lost, not jittered


@pytest.mark.parametrize(("change", "message"), [
    ({"imu_stamp_jitter": [1e-4, 2e-4]}, "2 values for 3 imu_names"),
    ({"imu_dropout": [0.1, 0.6, 0.0]}, "0.6 for left is outside"),
    ({"imu_stamp_jitter": [-1e-4]}, "outside"),
])
def test_bad_per_imu_values_are_refused(tmp_path: Path, change: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_scenario(scenario_file(tmp_path, **change))
