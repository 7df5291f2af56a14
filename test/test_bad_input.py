"""Bad input, in the engine and in replay: each gives a clear message or a counted rejection,
never a crash, and nothing already good is lost (issue 6, 'Bad input'; the fdi_node side is
test_nodes_inprocess.py). Truncated bags: the epochs before the break, flagged; a failure
mid-replay leaves no half-written output bag."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from helpers import SIGMA, T0_NS, config, geometry_params, run_sim
from skewed_imu_fdi.cli import replay as replay_cli
from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.inputs import NameMapper
from skewed_imu_fdi.io import bags as bagio
from skewed_imu_fdi.io import messages
from skewed_imu_fdi.io.bags import BagError, BagTruncated, BagWriter, joint_state
from skewed_imu_fdi.sim.sensor_model import Fault

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "config" / "dodecahedron6.yaml"
IDS = [f"gyro_{i + 1}" for i in range(6)]
DT = 5_000_000  # 200 Hz
HOURS = 3 * 3600 * 10**9


# --------------------------------------------------------------------------- the engine
def test_engine_message_problems_are_named_and_counted() -> None:
    cfg = config("dodecahedron6")
    mapper = NameMapper(cfg.sensor_ids)
    engine = FdiEngine(cfg)
    good = np.zeros(6)
    cases = [
        (([], []), "empty", "empty message"),
        ((IDS, np.zeros(5)), "wrong_length", "6 names but 5 velocities"),
        ((IDS[:5] + ["gyro_1"], np.zeros(6)), "duplicate_names", "duplicated names: gyro_1"),
        ((IDS[:5] + ["gyro_9"], np.zeros(6)), "unknown_names", "unknown names: gyro_9"),
        ((IDS, ["a"] * 6), "not_a_number", "not numbers"),
    ]
    assert engine.step_array(T0_NS, good).accepted
    for k, ((names, values), kind, text) in enumerate(cases, start=1):
        m, problem, got = mapper.to_array(names, values)
        assert m is None and got == kind and text in problem
        r = engine.reject(T0_NS + k * DT, problem, got)
        assert not r.accepted and r.rate is None and r.reason == problem
    assert engine.rejected == {c[1]: 1 for c in cases}
    # readings by name: an empty mapping, unknown names
    assert not engine.step(T0_NS + 10 * DT, {}).accepted
    r = engine.step(T0_NS + 11 * DT, {"gyro_1": 0.0, "gyro_x": 0.0})
    assert not r.accepted and "gyro_x" in r.reason
    assert engine.rejected["no_reading"] == 1 and engine.rejected["unknown_names"] == 2  # one name
    # a missing name is a silent sensor: the others give the rate, nothing is excluded
    m, problem, _ = mapper.to_array(IDS[1:], np.zeros(5))
    assert problem == "" and np.isnan(m[0]) and np.all(m[1:] == 0)
    r = engine.step_array(T0_NS + 12 * DT, m)
    assert r.accepted and "gyro_1" in r.reason and r.rate is not None
    assert engine.missing == {"gyro_1": 1} and engine.excluded == []


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_engine_non_finite_values(bad: float) -> None:
    cfg = config("cone5")
    engine = FdiEngine(cfg)
    assert engine.step_array(T0_NS, np.zeros(5)).accepted
    m = np.zeros(5)
    m[3] = bad
    r = engine.step_array(T0_NS + DT, m)
    assert r.accepted and "gyro_4" in r.reason and r.rate is not None
    assert np.all(np.isfinite(r.rate)) and np.all(np.isfinite(r.rate_covariance))
    r = engine.step_array(T0_NS + 2 * DT, np.full(5, bad))
    assert not r.accepted and r.rate is None and engine.rejected == {"no_reading": 1}
    assert engine.excluded == []


def test_engine_stamps_zero_duplicated_backwards_and_hours_ahead() -> None:
    cfg = config("dodecahedron6")
    engine = FdiEngine(cfg)
    m = np.zeros(6)
    assert engine.step_array(T0_NS, m).accepted
    kinds = []
    for stamp in (0, -5, T0_NS, T0_NS - DT):
        r = engine.step_array(stamp, m)
        assert not r.accepted and r.rate is None
        kinds.append(r.reason)
    assert kinds[:3] == ["stamp is zero or negative"] * 2 + ["duplicate stamp"]
    assert kinds[3].startswith("stamp 0.005 s behind the stream")
    assert engine.rejected == {"bad_stamp": 2, "duplicate_stamp": 1, "stamp_backwards": 1}
    # a jump of hours: the first epoch is held out until the next one follows it
    r = engine.step_array(T0_NS + HOURS, m)
    assert not r.accepted and engine.rejected["stamp_jump"] == 1
    r = engine.step_array(T0_NS + HOURS + DT, m)
    assert r.accepted and engine.gaps == 1 and r.rate is not None


def test_engine_rejected_epochs_change_nothing_that_was_good() -> None:
    """The same run with bad epochs interleaved: the same events and, bit for bit, the same
    rates for every good epoch (compensation on: the filter must not see them either)."""
    cfg = config("dodecahedron6", misalignment_stddev=1e-4, bias_stddev=1e-6)
    sim = run_sim(cfg.geometry, [Fault("gyro_2", "bias", 1.0, 200 * SIGMA)], seed=3,
                  duration=2.0)
    stamps = [T0_NS + j * DT for j in range(sim.t.size)]
    mapper = NameMapper(cfg.sensor_ids)
    clean, noisy = FdiEngine(cfg), FdiEngine(cfg)
    a, b = [], []
    for j, stamp in enumerate(stamps):
        a.append(clean.step_array(stamp, sim.readings[j]))
        b.append(noisy.step_array(stamp, sim.readings[j]))
        if j % 7 == 3:  # every kind of rejected epoch, again and again
            assert not noisy.step_array(stamp, sim.readings[j]).accepted
            assert not noisy.step_array(stamp - DT, sim.readings[j]).accepted
            assert not noisy.step_array(0, sim.readings[j]).accepted
            for names in ([], IDS + ["gyro_1"], IDS[:5] + ["x"]):
                m, problem, kind = mapper.to_array(names, np.zeros(len(names)))
                assert m is None
                noisy.reject(stamp, problem, kind)
    assert sum(noisy.rejected.values()) == 6 * sum(j % 7 == 3 for j in range(sim.t.size))
    ev = [(e.stamp_ns, e.kind, e.sensors) for e in clean.events]
    assert ev == [(e.stamp_ns, e.kind, e.sensors) for e in noisy.events]
    assert [k for _, k, _ in ev] == ["detected", "isolated"]
    for x, y in zip(a, b, strict=True):
        assert (x.rate is None) == (y.rate is None)
        if x.rate is not None:
            assert np.array_equal(x.rate, y.rate) and np.array_equal(x.rate_covariance,
                                                                     y.rate_covariance)


def test_step_array_with_the_wrong_length_is_a_counted_rejection() -> None:
    """step_array with 5, 7 or 0 readings for 6 sensors: rejected and counted before any
    state changes, so the next good epoch goes through."""
    engine = FdiEngine(config("dodecahedron6"))
    assert engine.step_array(T0_NS, np.zeros(6)).accepted
    for k, size in enumerate((5, 7, 0), start=1):
        before = (engine.sample, engine.gate.last_stamp_ns)
        try:
            r = engine.step_array(T0_NS + k * DT, np.zeros(size))
        except ValueError as exc:  # acceptable only if nothing moved and it says why
            assert (engine.sample, engine.gate.last_stamp_ns) == before
            assert "6" in str(exc)
        else:
            assert not r.accepted and r.rate is None
    assert engine.step_array(T0_NS + 10 * DT, np.zeros(6)).accepted
    assert engine.rejected == {"wrong_length": 3}


def _cfg(**override: Any) -> FdiConfig:
    params = yaml.safe_load(PARAMS.read_text())["/**"]["ros__parameters"]
    params.update(override)
    return FdiConfig.from_parameters(params)


BAD_PARAMETERS = [
    ({"noise_stddev": "loud"}, "parameter 'noise_stddev' must be a number"),
    ({"window": 2.5}, "parameter 'window' must be an integer"),
    ({"snapshot_test": "yes"}, "parameter 'snapshot_test' must be true or false"),
    ({"sensor_ids": "gyro_1"}, "parameter 'sensor_ids' must be a list"),
    ({"sensor_axes": ["x"] * 18}, "parameter 'sensor_axes' must be a list of numbers"),
    ({"window": 0}, "parameter 'window' is 0, must be >= 1"),
    ({"false_alarm_probability": 0.9}, "parameter 'false_alarm_probability' is 0.9, must be <="),
    ({"noise_stddev": 0.0}, "parameter 'noise_stddev' is 0.0, must be >= 1e-12"),
    ({"missing_timeout": -1.0}, "parameter 'missing_timeout' is -1.0, must be >= 0.001"),
    ({"max_simultaneous_faults": 4}, "parameter 'max_simultaneous_faults' is 4, must be <= 3"),
    ({"sensor_axes": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0] * 3}, "fewer than 3 dimensions"),
    ({"sensor_axes": [1.0, 0.0, 0.0] * 6}, "fewer than 3 dimensions"),
    ({"sensor_axes": [2.0, 0.0, 0.0] + [0.0, 1.0, 0.0] * 5}, "axis of gyro_1 has length 2"),
    ({"sensor_axes": [1.0, 0.0, 0.0] * 5}, "sensor_axes has 15 values, expected 3 per sensor"),
    ({"sensor_ids": IDS[:5] + ["gyro_1"]}, "duplicate sensor ids: gyro_1"),
    ({"sensor_ids": IDS[:3], "sensor_axes": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]},
     "at least 4 are needed"),
    ({"sensor_axes": [float("nan")] + [0.0] * 17}, "not finite"),
]


@pytest.mark.parametrize(("override", "needle"), BAD_PARAMETERS)
def test_engine_bad_parameters(override: dict, needle: str) -> None:
    with pytest.raises(ConfigError) as exc:
        _cfg(**override)
    text = str(exc.value)
    assert needle in text and "\n" not in text, text


# --------------------------------------------------------------------------------- replay
def _write(path: Path, epochs: list[tuple[int, list[str], Any]],
           raw: dict[int, bytes] | None = None, topic: str = "imu_array/rates") -> Path:
    """A rates bag; `raw` replaces epoch k by already serialized bytes."""
    with BagWriter(path) as bag:
        bag.add_topic(topic, bagio.JOINT_STATE_TYPE)
        for k, (stamp, names, values) in enumerate(epochs):
            log = max(stamp, 1)
            if raw and k in raw:
                bag.write_raw(topic, log, raw[k])
            else:
                bag.write(topic, log, joint_state(stamp, "imu_array", names, values))
    return path


def _raw_joint_state(stamp: int, names: list[str], velocity: np.ndarray) -> bytes:
    """A JointState whose arrays disagree in length (joint_state refuses to build one)."""
    js = joint_state(stamp, "imu_array", names, np.zeros(len(names)))
    js.velocity = np.asarray(velocity, dtype=np.float64)
    return bytes(bagio.TYPESTORE.serialize_cdr(js, bagio.JOINT_STATE_TYPE))


def _run(tmp_path: Path, bag: Path, *extra: str,
         params: Path = PARAMS) -> tuple[int, dict[str, Any], Path]:
    events = tmp_path / f"{bag.name}.events.json"
    out = tmp_path / f"{bag.name}.out"
    rc = replay_cli.main([str(bag), "--params-file", str(params), "--events", str(events),
                          "--output", str(out), "-q", *extra])
    return rc, json.loads(events.read_text()), out


def _healthy(seconds: float = 3.0, seed: int = 5) -> list[tuple[int, list[str], Any]]:
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, seed=seed, duration=seconds)
    return [(T0_NS + j * DT, list(IDS), sim.readings[j]) for j in range(sim.t.size)]


def test_replay_bad_messages_are_counted_and_the_good_ones_kept(tmp_path: Path) -> None:
    good = _healthy()
    n = len(good)
    rows = list(good)
    raw = {}
    bad = {  # position in the file -> what is wrong with it
        10: (T0_NS + 10 * DT + 1, [], np.zeros(0)),  # empty
        20: (T0_NS + 20 * DT + 1, IDS[:5] + ["gyro_1"], np.zeros(6)),  # duplicated
        30: (T0_NS + 30 * DT + 1, IDS[:5] + ["gyro_7"], np.zeros(6)),  # unknown
        40: (0, IDS, np.zeros(6)),  # stamp zero
        51: (T0_NS + 50 * DT, IDS, np.zeros(6)),  # the stamp of the epoch before, again
    }
    wrong_length_at = 60
    for pos in sorted(bad, reverse=True):
        rows.insert(pos, bad[pos])
    rows.insert(wrong_length_at, (T0_NS + 60 * DT + 1, IDS, np.zeros(6)))
    raw[wrong_length_at] = _raw_joint_state(T0_NS + 60 * DT + 1, IDS, np.zeros(5))
    # accepted, with a silent sensor: a missing name, NaN, inf
    partial = {70: "missing", 80: "nan", 90: "inf"}
    for pos, what in partial.items():
        stamp, names, values = rows[pos]
        values = np.array(values, dtype=float)
        if what == "missing":
            names, values = names[1:], values[1:]
        else:
            values[2 if what == "nan" else 4] = np.nan if what == "nan" else np.inf
        rows[pos] = (stamp, names, values)
    # going backwards in the file (replay goes by stamp) and jumping ahead by hours
    rows[100], rows[101] = rows[101], rows[100]
    rows += [(T0_NS + HOURS + j * DT, list(IDS), good[j][2]) for j in range(100)]
    bag = _write(tmp_path / "bad", rows, raw)
    rc, got, out = _run(tmp_path, bag)
    assert rc == 0
    # the first epoch hours ahead is held out until the next one follows it (stamp_jump)
    assert got["rejected"] == {"bad_stamp": 1, "duplicate_names": 1, "duplicate_stamp": 1,
                               "empty": 1, "stamp_jump": 1, "unknown_names": 1,
                               "wrong_length": 1}
    assert got["samples"] == len(rows) == n + 100 + 6
    assert got["events"] == [] and got["excluded"] == []
    assert "truncated" not in got
    # the good epochs give the rates they give without the bad ones, bit for bit
    clean = _write(tmp_path / "clean", good)
    _, ref, ref_out = _run(tmp_path, clean)
    assert ref["rejected"] == {} and ref["samples"] == n
    rates = {bagio.stamp_to_ns(m.header.stamp): m for _, _, m in
             bagio.read_messages(out, "fdi/imu")}
    ref_rates = [m for _, _, m in bagio.read_messages(ref_out, "fdi/imu")]
    assert len(ref_rates) == n
    silent = {rows[p][0] for p in partial}
    for m in ref_rates:
        stamp = bagio.stamp_to_ns(m.header.stamp)
        got_m = rates[stamp]
        if stamp in silent:  # the rate from the five that reported
            continue
        assert (got_m.angular_velocity.x, got_m.angular_velocity.y, got_m.angular_velocity.z) \
            == (m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z)
    assert len(rates) == n + 99  # every accepted epoch has its rate, hours later too


def test_replay_a_bag_without_the_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    bag = _write(tmp_path / "other", _healthy(0.2), topic="some/other_topic")
    with pytest.raises(SystemExit) as exc:
        replay_cli.main([str(bag), "--params-file", str(PARAMS), "--output",
                         str(tmp_path / "out")])
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "topic /imu_array/rates not in bag" in err
    assert "/some/other_topic" in err
    assert not (tmp_path / "out").exists()


def _truncate(src: Path, dst: Path, fraction: float) -> Path:
    shutil.copytree(src, dst)
    mcap = next(dst.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * fraction)])
    return dst


def test_replay_a_truncated_bag_gives_the_results_up_to_the_break(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    name = "single_fault_dodecahedron6"
    params = REPO / "config" / "scenarios" / f"{name}.yaml"
    full_rc, full, _ = _run(tmp_path, REPO / "bags" / name, params=params)
    assert full_rc == 0 and full["samples"] == 800
    bag = _truncate(REPO / "bags" / name, tmp_path / "cut", 0.6)
    capsys.readouterr()
    rc, got, out = _run(tmp_path, bag, params=params)
    assert rc == replay_cli.EXIT_TRUNCATED == 3
    err = capsys.readouterr().err
    assert "replay: warning: bag" in err and "is truncated" in err
    assert got["truncated"] is True and "truncated" in got["warning"]
    assert f"read the {got['samples']} messages" in got["warning"]
    assert 300 < got["samples"] < 800
    # everything before the break is what the whole bag gives there
    last = 1700000000.0 + (got["samples"] - 1) / 200.0
    assert got["events"] == [e for e in full["events"] if e["stamp"] <= last]
    assert got["excluded"] == ["gyro_3"]
    rates = list(bagio.read_messages(out, "fdi/imu"))  # a complete, readable output bag
    assert 0 < len(rates) <= got["samples"]
    # the rates before the break, from a bag cut inside its one chunk, are the bag's own
    msgs = list(bagio.read_rates(REPO / "bags" / name))[: got["samples"]]
    with pytest.raises(BagTruncated) as exc:
        cut = []
        for m in bagio.read_rates(bag):
            cut.append(m)
    assert exc.value.messages == len(cut) == got["samples"]
    for a, b in zip(cut, msgs, strict=True):
        assert a.stamp_ns == b.stamp_ns and np.array_equal(a.velocities, b.velocities)


@pytest.mark.parametrize("fraction", [0.0005, 0.002])
def test_replay_a_bag_truncated_before_any_epoch(tmp_path: Path, fraction: float,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bag = _truncate(REPO / "bags" / "healthy_dodecahedron6", tmp_path / "cut", fraction)
    with pytest.raises(SystemExit) as exc:
        replay_cli.main([str(bag), "--params-file", str(PARAMS), "--events",
                         str(tmp_path / "e.json")])
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "imu_array/rates" in err
    assert not (tmp_path / "e.json").exists()


def test_a_bare_truncated_mcap_file_too(tmp_path: Path) -> None:
    src = next((REPO / "bags" / "healthy_dodecahedron6").glob("*.mcap"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    with pytest.raises(BagTruncated) as exc:
        list(bagio.read_rates(cut))
    assert exc.value.messages > 0 and "cut.mcap stops mid-record" in str(exc.value)


class _Boom(OSError):
    pass


def test_a_failure_mid_replay_leaves_no_output_bag(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    from skewed_imu_fdi.outputs import fdi_outputs

    calls = {"n": 0}
    real_publish = fdi_outputs.FdiOutputs.publish
    real_quiet = fdi_outputs.FdiOutputs.publish_quiet

    def count(epochs: int) -> None:  # the disk fills up at the 300th epoch
        if calls["n"] < 300 <= calls["n"] + epochs:
            calls["n"] = 300
            raise _Boom(28, "No space left on device")
        calls["n"] += epochs

    def failing(self: Any, res: Any) -> Any:
        count(1)
        return real_publish(self, res)

    def failing_quiet(self: Any, run: Any) -> Any:  # the quiet runs of replay's blocks
        count(len(run))
        return real_quiet(self, run)

    monkeypatch.setattr(fdi_outputs.FdiOutputs, "publish", failing)
    monkeypatch.setattr(fdi_outputs.FdiOutputs, "publish_quiet", failing_quiet)
    out = tmp_path / "out"
    events = tmp_path / "events.json"
    with pytest.raises(SystemExit) as exc:
        replay_cli.main([str(REPO / "bags" / "healthy_dodecahedron6"), "--params-file",
                         str(PARAMS), "--output", str(out), "--events", str(events)])
    assert exc.value.code == 1 and calls["n"] == 300
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "No space left on device" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no bag, no partial, no JSON
    # and a replay that is not interrupted writes its bag where it was asked to
    monkeypatch.setattr(fdi_outputs.FdiOutputs, "publish", real_publish)
    monkeypatch.setattr(fdi_outputs.FdiOutputs, "publish_quiet", real_quiet)
    assert replay_cli.main([str(REPO / "bags" / "healthy_dodecahedron6"), "--params-file",
                            str(PARAMS), "--output", str(out), "-q"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_crash_mid_replay_leaves_no_output_bag(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"n": 0}
    real = FdiEngine.step_block

    def crashing(self: FdiEngine, *args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1  # replay with outputs: a block per period of the diagnostics
        if calls["n"] == 3:
            raise RuntimeError("injected")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(FdiEngine, "step_block", crashing)
    config = replay_cli.fdi_config_from_file(PARAMS)
    with pytest.raises(RuntimeError, match="injected"):
        replay_cli.replay(REPO / "bags" / "healthy_dodecahedron6", config,
                          output=tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


PARAMETER_FILES = [
    ({"window": "50"}, "parameter 'window' must be an integer"),
    ({"snapshot_test": "yes"}, "parameter 'snapshot_test' must be true or false"),
    ({"sensor_ids": "gyro_1"}, "parameter 'sensor_ids' must be a list"),
    ({"false_alarm_probability": 0.9}, "parameter 'false_alarm_probability' is 0.9"),
    ({"missing_timeout": 0.0}, "parameter 'missing_timeout' is 0.0, must be >= 0.001"),
    ({"noise_stddev": -1e-5}, "parameter 'noise_stddev' is -1e-05, must be >= 1e-12"),
    ({"sensor_axes": [0.6, 0.8, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] * 2},
     "fewer than 3 dimensions"),
    ({"sensor_axes": [1.0, 0.0, 0.0] * 6}, "fewer than 3 dimensions"),
]


@pytest.mark.parametrize(("override", "needle"), PARAMETER_FILES)
def test_replay_bad_parameter_files(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    override: dict, needle: str) -> None:
    doc = yaml.safe_load(PARAMS.read_text())
    doc["/**"]["ros__parameters"].update(override)
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump(doc))
    with pytest.raises(SystemExit) as exc:
        replay_cli.main([str(REPO / "bags" / "healthy_dodecahedron6"), "--params-file",
                         str(params), "--output", str(tmp_path / "out"), "--events",
                         str(tmp_path / "e.json")])
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.yaml"]


def test_replay_a_parameter_file_that_is_not_a_mapping(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    params = tmp_path / "p.yaml"
    params.write_text("- just\n- a list\n")
    with pytest.raises(SystemExit) as exc:
        replay_cli.main([str(REPO / "bags" / "healthy_dodecahedron6"), "--params-file",
                         str(params)])
    assert exc.value.code == 1
    assert "must map node names" in capsys.readouterr().err


def test_bag_error_for_truncated_is_a_bag_error() -> None:
    assert issubclass(BagTruncated, BagError)


# ------------------------------------------------- issue 11: outputs and inputs of the tools
def _one_line_error(capsys: pytest.CaptureFixture[str], main: Any, argv: list[str],
                    needle: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_a_parameter_file_that_is_not_utf8(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    params = tmp_path / "p.yaml"
    params.write_bytes(PARAMS.read_bytes().replace(b"gyro_1", b"gyro_\xe9", 1))
    _one_line_error(capsys, replay_cli.main,
                    [str(REPO / "bags" / "healthy_dodecahedron6"), "--params-file",
                     str(params)], "not UTF-8")


def test_replay_events_not_writable_leaves_no_output_bag(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = tmp_path / "out"
    _one_line_error(capsys, replay_cli.main,
                    [str(REPO / "bags" / "healthy_dodecahedron6"), "--params-file", str(PARAMS),
                     "--output", str(out), "--events", str(blocker / "e.json")],
                    "--events")
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.parametrize(("override", "needle"), [
    ({"duration": 1e12}, "epochs, more than"),
    ({"fault_sensors": ["gyro_1"], "fault_kinds": ["bias"], "fault_starts": [1.0],
      "fault_magnitudes": [float("nan")]}, "'fault_magnitudes' must be finite"),
    ({"motion_amplitude": [1.0, float("inf"), 0.0]}, "'motion_amplitude' must be finite"),
])
def test_simulate_refuses_before_writing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         override: dict, needle: str) -> None:
    from skewed_imu_fdi.cli import simulate as simulate_cli

    doc = yaml.safe_load((REPO / "config" / "scenarios" / "paper_cone5.yaml").read_text())
    doc["/**"]["ros__parameters"].update(override)
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump(doc))
    _one_line_error(capsys, simulate_cli.main,
                    ["--params-file", str(params), "--output", str(tmp_path / "bag")], needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.yaml"]


@pytest.mark.parametrize("tool", ["evaluate", "campaign", "compensation_report"])
def test_an_unwritable_output_fails_before_any_computation(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], tool: str) -> None:
    """One line at once, not a traceback after the whole computation (which would take
    minutes: the test would time out long before)."""
    import importlib
    import time

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    module = importlib.import_module(f"skewed_imu_fdi.tools.{tool}")
    argv = {"evaluate": ["--out", str(blocker / "dir"), "--runs", "1000"],
            "campaign": ["--json", str(blocker / "c.json"), "--no-progress"],
            "compensation_report": ["--json", str(blocker / "r.json")]}[tool]
    t0 = time.perf_counter()
    _one_line_error(capsys, module.main, argv, "not writable")
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("compensation", ["off", "on"])
@pytest.mark.parametrize("value", [1e300, 1e160, -1e200, 5e3])
def test_a_non_physical_reading_is_never_a_rate_nor_a_nan_statistic(compensation: str,
                                                                     value: float) -> None:
    """One reading of 1e300 (or 1e160) on one gyro: that gyro is silent for the epoch
    (counted), the rate comes from the others and is right, no statistic is NaN, the filter
    never sees it; the same reading for longer than missing_timeout isolates the gyro."""
    kw = {} if compensation == "off" else {"misalignment_stddev": 1e-4, "bias_stddev": 1e-6}
    cfg = config("dodecahedron6", **kw)
    sim = run_sim(cfg.geometry, seed=2, duration=3.0)
    readings = sim.readings.copy()
    readings[300, 1] = value  # once, at 1.5 s
    readings[400:, 4] = value  # gyro_5 corrupted from 2 s on
    engine = FdiEngine(cfg)
    results = []
    for j, m in enumerate(readings):
        results.append(engine.step_array(T0_NS + j * DT, m))
        assert np.all(np.isfinite(results[-1].snapshot_statistics))
        assert np.all(np.isfinite(results[-1].statistics))
    r = results[300]
    assert r.accepted and "gyro_2" in r.reason and r.rate is not None
    assert np.abs(r.rate - sim.truth[300]).max() < 1e-5
    for j, r in enumerate(results):
        if r.rate is not None:
            err = r.rate - sim.truth[j]
            assert err @ np.linalg.solve(r.rate_covariance, err) < 50.0, j
    assert engine.gate.nonphysical["gyro_2"] == 1
    assert engine.excluded_ids == ["gyro_5"]
    assert [e.kind for e in engine.events] == ["isolated"]
    assert "physical" in engine.exclusion_log[0][2]
    if engine.filter is not None:
        assert np.all(np.isfinite(engine.filter.x)) and np.all(np.isfinite(engine.filter.P))
    from skewed_imu_fdi.outputs.reporting import diagnostic_statuses

    status = dict(diagnostic_statuses(engine.status(), engine.config, "fdi_node")[-1].values)
    assert status["non-physical readings from gyro_2"] == "1"


def _stream(cfg: FdiConfig, seed: int = 3, duration: float = 4.0) -> tuple[Any, np.ndarray]:
    sim = run_sim(cfg.geometry, [Fault("gyro_3", "bias", 3.0, 20 * SIGMA)], seed=seed,
                  duration=duration)
    return sim, T0_NS + np.arange(sim.t.size, dtype=np.int64) * DT


def test_one_message_stamped_10_s_ahead_is_an_outlier() -> None:
    """Issue 11: it was the new time base, and every later epoch was rejected as 'stamp
    backwards' for 10 s while the diagnostics said all was well. Now it alone is rejected
    and counted, the rate keeps coming, and the fault after it is isolated."""
    cfg = config("dodecahedron6")
    sim, stamps = _stream(cfg)
    engine = FdiEngine(cfg)
    results = []
    for j, m in enumerate(sim.readings):
        if j == 200:
            results.append(engine.step_array(int(stamps[j]) + 10 * 10**9, m))
            continue
        results.append(engine.step_array(int(stamps[j]), m))
    assert not results[200].accepted and "ahead of the stream" in results[200].reason
    assert engine.rejected == {"stamp_jump": 1}
    assert all(r.accepted for j, r in enumerate(results) if j != 200)
    assert all(r.rate is not None for r in results[201:590])  # before the fault at 3 s
    assert engine.excluded_ids == ["gyro_3"] and engine.gaps == 0


def test_a_real_gap_costs_one_epoch() -> None:
    cfg = config("dodecahedron6")
    engine = FdiEngine(cfg)
    m = np.zeros(6)
    for j in range(10):
        assert engine.step_array(T0_NS + j * DT, m).accepted
    resumed = T0_NS + 30 * 10**9  # the stream stops for 30 s, then goes on
    assert not engine.step_array(resumed, m).accepted
    assert all(engine.step_array(resumed + k * DT, m).accepted for k in range(1, 20))
    assert engine.gaps == 1 and engine.rejected == {"stamp_jump": 1}


def _rates_bag(path: Path, stamps: list[tuple[int, int]], readings: np.ndarray) -> None:
    """A bag whose header stamps are (sec, nanosec) as given, even negative; log times
    increase."""
    with BagWriter(path, overwrite=True) as bag:
        bag.add_topic("imu_array/rates", bagio.JOINT_STATE_TYPE)
        for j, (sec, nsec) in enumerate(stamps):
            msg = messages._JointState(
                header=messages._Header(stamp=messages._Time(sec=sec, nanosec=nsec),
                                     frame_id="imu_array"),
                name=IDS, position=np.zeros(0), velocity=np.asarray(readings[j], float),
                effort=np.zeros(0))
            bag.write("imu_array/rates", T0_NS + j * DT, msg)


@pytest.mark.parametrize("where", [0, 300])
def test_replay_a_negative_stamp_is_one_rejected_epoch(tmp_path: Path, where: int) -> None:
    """Issue 11: replay refused the whole bag (exit 1, 'negative stamp'). Now that epoch is
    rejected and counted, the rest replayed, the later fault isolated; with --output too."""
    cfg = config("dodecahedron6")
    sim, stamps = _stream(cfg)
    pairs = [divmod(int(s), 10**9) for s in stamps]
    pairs[where] = (-1, 0)
    bag = tmp_path / "in"
    _rates_bag(bag, pairs, sim.readings)
    params = tmp_path / "p.yaml"
    params.write_text(PARAMS.read_text())
    events = tmp_path / "e.json"
    rc = replay_cli.main([str(bag), "--params-file", str(params), "--output",
                          str(tmp_path / "out"), "--events", str(events), "-q"])
    assert rc == 0
    doc = json.loads(events.read_text())
    assert doc["rejected"] == {"bad_stamp": 1}
    assert doc["excluded"] == ["gyro_3"]
    assert (tmp_path / "out" / "metadata.yaml").is_file()


@pytest.mark.parametrize("case", ["id_never_in_the_bag", "extra_name_everywhere",
                                  "short_velocity_everywhere"])
def test_replay_refuses_data_that_cannot_be_the_array(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str],
                                                      case: str) -> None:
    """Issue 11: exit 0, every epoch rejected, and the summary claimed 'double_isolation, no
    fault detected'. Now one line names what does not match, and nothing is written."""
    cfg = config("dodecahedron6")
    sim, stamps = _stream(cfg, duration=1.0)
    doc = yaml.safe_load(PARAMS.read_text())
    rp = doc["/**"]["ros__parameters"]
    names, values = list(IDS), sim.readings
    if case == "id_never_in_the_bag":  # the parameters name a seventh gyro
        rp["sensor_ids"] = [*IDS, "gyro_7"]
        rp["sensor_axes"] = [*rp["sensor_axes"], 0.0, 0.0, 1.0]
        needle = "never in the bag: gyro_7"
    elif case == "extra_name_everywhere":
        names = [*IDS, "gyro_x"]
        values = np.column_stack([values, values[:, 0]])
        needle = "unknown names: gyro_x"
    else:
        values = values[:, :5]
        needle = "6 names but 5 velocities"
    bag = tmp_path / "in"
    with BagWriter(bag, overwrite=True) as w:
        w.add_topic("imu_array/rates", bagio.JOINT_STATE_TYPE)
        for j, st in enumerate(stamps):
            msg = messages._JointState(
                header=messages._Header(stamp=messages._Time(*divmod(int(st), 10**9)),
                                     frame_id="imu_array"),
                name=names, position=np.zeros(0), velocity=np.asarray(values[j], float),
                effort=np.zeros(0))
            w.write("imu_array/rates", int(st), msg)
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    _one_line_error(capsys, replay_cli.main,
                    [str(bag), "--params-file", str(params), "--output", str(out),
                     "--events", str(tmp_path / "e.json")], needle)
    assert not out.exists() and not (tmp_path / "e.json").exists()


@pytest.mark.parametrize("compensation", ["off", "on"])
def test_a_gyro_silent_19_epochs_in_20_and_a_fault_on_another(compensation: str) -> None:
    """Issue 11: those epochs skipped every test, yet their rate used the faulty gyro: rates
    1,300 σ off the truth with the normal covariance. Now an epoch with a silent gyro tests
    the gyros that reported (no rate where they disagree), and the gyro that keeps dropping
    out is excluded; the faulty one is isolated. No rate is ever far outside its covariance."""
    kw = {} if compensation == "off" else {"misalignment_stddev": 1e-4, "bias_stddev": 1e-6}
    cfg = config("dodecahedron6", **kw)
    # the fault starts while gyro_1 is dropping out, before it is excluded
    sim = run_sim(cfg.geometry, [Fault("gyro_3", "bias", 0.55, 1000 * SIGMA)], seed=6,
                  duration=3.0)
    readings = sim.readings.copy()
    j = np.arange(readings.shape[0])
    readings[(j % 20 != 0) & (j >= 100), 0] = np.nan  # gyro_1 there 1 epoch in 20 from 0.5 s
    engine = FdiEngine(cfg)
    worst = 0.0
    for k, m in enumerate(readings):
        r = engine.step_array(T0_NS + k * DT, m)
        if r.rate is not None:
            e = r.rate - sim.truth[k]
            worst = max(worst, float(e @ np.linalg.solve(r.rate_covariance, e)))
    assert worst < 40.0  # chi-square(3) beyond 1e-8 is 40.5
    assert engine.excluded_ids == ["gyro_1", "gyro_3"]
    log = {sensors: reason for _, sensors, reason in engine.exclusion_log}
    assert "silent in" in log[("gyro_1",)]
    iso = [e for e in engine.events if e.kind == "isolated" and e.sensors == ("gyro_3",)]
    assert iso and (iso[0].stamp_ns - T0_NS) / 1e9 - 0.55 < 1.0
    # epochs with gyro_1 silent and the fault present: the reporting gyros' own test saw it
    assert engine.partial.alarms > 0


def test_live_a_configured_id_that_never_reports_is_an_error() -> None:
    """Issue 11, live side: a parameter file with a sensor id the driver never sends, or
    messages that are all rejected (an unknown extra name in every one): the summary status
    is ERROR and names the ids, instead of claiming full redundancy."""
    from skewed_imu_fdi.outputs.reporting import ERROR, diagnostic_statuses

    params = {**geometry_params("dodecahedron6"), "noise_stddev": SIGMA}
    params["sensor_ids"] = [*IDS, "gyro_7"]
    params["sensor_axes"] = [*params["sensor_axes"], 0.0, 0.0, 1.0]
    cfg = FdiConfig.from_parameters(params)
    mapper = NameMapper(cfg.sensor_ids)
    engine = FdiEngine(cfg)
    sim, stamps = _stream(config("dodecahedron6"), duration=0.5)
    for j, m in enumerate(sim.readings):
        arr, problem, kind = mapper.to_array(IDS, m)
        engine.step_array(int(stamps[j]), arr)
    status = diagnostic_statuses(engine.status(), engine.config, "fdi_node")[-1]
    assert status.level == ERROR and "gyro_7 never reported" in status.message
    assert engine.excluded_ids == ["gyro_7"]
    assert "never reported" in engine.exclusion_log[0][2]
    # every message rejected: every id named
    engine = FdiEngine(config("dodecahedron6"))
    mapper = NameMapper(IDS)
    for j, m in enumerate(sim.readings[:40]):
        arr, problem, kind = mapper.to_array([*IDS, "gyro_x"], [*m, 0.0])
        engine.reject(int(stamps[j]), problem, kind)
    status = diagnostic_statuses(engine.status(), engine.config, "fdi_node")[-1]
    assert status.level == ERROR and "gyro_1, gyro_2" in status.message
    assert "never reported in 40 epochs" in status.message


@pytest.mark.parametrize("case", ["future_stamp", "negative_stamp", "huge_reading",
                                  "dropping_out"])
def test_live_and_replay_agree_on_hostile_messages(tmp_path: Path, case: str) -> None:
    """The same messages in arrival order (fdi_node's path: NameMapper, then the engine)
    and replayed from a bag (sorted by stamp): the same events (stamp, kind, sensors), the
    same rejections and exclusions. (A message replay moves, the one stamped ahead, shifts
    the sample numbers after it by one: stamps are what agree.)"""
    cfg = config("dodecahedron6")
    sim, stamps = _stream(cfg)
    pairs = [divmod(int(s), 10**9) for s in stamps]
    readings = sim.readings.copy()
    if case == "future_stamp":
        pairs[200] = divmod(int(stamps[200]) + 10 * 10**9, 10**9)
    elif case == "negative_stamp":
        pairs[200] = (-1, 0)
    elif case == "huge_reading":
        readings[200, 1] = 1e300
    else:
        j = np.arange(readings.shape[0])
        readings[(j % 20 != 0) & (j >= 100), 0] = np.nan
    bag = tmp_path / "in"
    _rates_bag(bag, pairs, readings)
    params = tmp_path / "p.yaml"
    params.write_text(PARAMS.read_text())
    events = tmp_path / "e.json"
    assert replay_cli.main([str(bag), "--params-file", str(params), "--events", str(events),
                            "-q"]) == 0
    replayed = json.loads(events.read_text())
    live = FdiEngine(replay_cli.fdi_config_from_file(params))
    mapper = NameMapper(live.sensor_ids)
    for (sec, nsec), m in zip(pairs, readings, strict=True):
        arr, problem, kind = mapper.to_array(IDS, m)
        stamp = sec * 10**9 + nsec
        if arr is None:
            live.reject(stamp, problem, kind)
        else:
            live.step_array(stamp, arr)
    got = live.summary()
    assert [(e["stamp"], e["kind"], e["sensors"]) for e in got["events"]] == \
        [(e["stamp"], e["kind"], e["sensors"]) for e in replayed["events"]]
    assert got["excluded"] == replayed["excluded"] and got["rejected"] == replayed["rejected"]
    assert "gyro_3" in got["excluded"]  # the fault at 3 s, after the hostile message
