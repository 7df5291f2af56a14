"""fdi/statistics (written by replay through fdi_outputs) and the plot command on a replayed
committed bag."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helpers import SIGMA, T0_NS, config
from skewed_imu_fdi.cli import plot
from skewed_imu_fdi.cli.replay import fdi_config_from_file, replay
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.io.bags import (
    DIAGNOSTIC_ARRAY_TYPE,
    TYPESTORE,
    diagnostic_array,
    encode_diagnostic_array,
    list_topics,
    read_messages,
)
from skewed_imu_fdi.outputs.fdi_outputs import FdiOutputs, statistics_statuses

REPO = Path(__file__).resolve().parents[1]
NAME = "double_fault_dodecahedron6"
BAG = REPO / "bags" / NAME
PARAMS = REPO / "config" / "scenarios" / f"{NAME}.yaml"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The committed double-fault bag replayed with each statistics mode."""
    base = tmp_path_factory.mktemp("replayed")
    config = fdi_config_from_file(PARAMS)
    out = {}
    for mode in ("off", "diagnostics", "every_epoch"):
        out[mode] = base / mode
        replay(BAG, config, output=out[mode], statistics=mode)
    return out


def _stats(bag: Path) -> list:
    return [m for _, _, m in read_messages(bag, "fdi/statistics")]


def test_statistics_modes(replayed: dict[str, Path]) -> None:
    assert "/fdi/statistics" not in list_topics(replayed["off"])
    diags = [m for _, _, m in read_messages(replayed["diagnostics"], "/diagnostics")]
    with_diag = _stats(replayed["diagnostics"])
    # with the diagnostics: the same epochs (10 Hz of stamp time and every event)
    assert [m.header.stamp for m in with_diag] == [m.header.stamp for m in diags]
    every = _stats(replayed["every_epoch"])
    assert len(every) == 800
    assert list_topics(replayed["every_epoch"])["/fdi/statistics"] == (
        "diagnostic_msgs/msg/DiagnosticArray")
    # the first is the array-wide status, then one per hypothesis: all, 6 + 15 leave-outs
    first = every[0].status
    assert first[0].name == "fdi_node: tests"
    assert [s.name for s in first[1:3]] == ["fdi_node: all", "fdi_node: without gyro_1"]
    assert len(first) == 1 + 1 + 6 + 15
    values = {kv.key: kv.value for kv in first[1].values}
    assert set(values) == {"statistic", "snapshot statistic", "threshold", "dof"}
    assert values["dof"] == "3"


def test_isolation_epoch_reports_the_hypotheses_it_was_tested_with(
    replayed: dict[str, Path],
) -> None:
    """At the epoch that isolates gyro_1 and gyro_4 the statistics are those of the six
    sensors (the exclusion applies to the next epoch), and the event is in the message."""
    every = _stats(replayed["every_epoch"])
    iso = [m for m in every
           if "isolated gyro_1+gyro_4" in {kv.key: kv.value for kv in m.status[0].values}
           ["events"]]
    assert len(iso) == 1
    k = every.index(iso[0])
    assert len(iso[0].status) == 23
    by_name = {s.name: s for s in iso[0].status}
    blind = {kv.key: kv.value for kv in by_name["fdi_node: without gyro_1+gyro_4"].values}
    assert float(blind["statistic"]) < float(blind["threshold"])
    assert blind["consistent"] == "true"
    assert float(blind["isolation statistic"]) < float(blind["isolation threshold"])
    assert by_name["fdi_node: without gyro_1+gyro_4"].level == 0
    for name, st in by_name.items():
        if "without" in name and name != "fdi_node: without gyro_1+gyro_4":
            assert st.level == 1, name  # every other leave-out test rejects
    # the next epoch: four sensors left, detection only
    nxt = [s.name for s in every[k + 1].status]
    active = {kv.key: kv.value for kv in every[k + 1].status[0].values}["active sensors"]
    assert active == "gyro_2 gyro_3 gyro_5 gyro_6"
    assert "fdi_node: without gyro_1+gyro_4" not in nxt


def test_outputs_reject_an_unknown_mode() -> None:
    with pytest.raises(ValueError, match="every_epoch"):
        FdiOutputs(fdi_config_from_file(PARAMS), "fdi_node", sink=None, statistics="always")  # type: ignore[arg-type]


def test_plot_a_replayed_bag(replayed: dict[str, Path], tmp_path: Path) -> None:
    run = plot.load_run(replayed["every_epoch"], truth_bag=BAG)
    assert run.detector == "mvt"
    assert [e for _, e in run.events] == ["detected", "isolated gyro_1+gyro_4"]
    assert set(run.fault_starts) == {"gyro_1", "gyro_4"}
    assert len(run.truth) == 800 and run.rate
    blind = run.hypotheses["without gyro_1+gyro_4"]
    assert np.all(np.array(blind.statistic) < np.array(blind.threshold))
    iso_stamp = next(s for s, e in run.events if e.startswith("isolated"))
    other = run.hypotheses["without gyro_2+gyro_6"]
    at = other.stamps.index(iso_stamp)
    # the isolation test (on the mean since the detection) has rejected the other pair
    assert other.isolation[at] > other.isolation_threshold[at]
    assert blind.isolation[at] < blind.isolation_threshold[at]
    out = tmp_path / "figure.png"
    assert plot.main([str(replayed["every_epoch"]), "--truth", str(BAG), "--out", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == PNG and len(data) > 20_000
    # the sparse statistics (diagnostics rate) plot too; the default name is beside the bag
    assert plot.main([str(replayed["diagnostics"])]) == 0
    assert (replayed["diagnostics"].parent / "diagnostics.png").read_bytes()[:8] == PNG


def test_plot_without_statistics_fails_in_one_line(
    replayed: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        plot.main([str(replayed["off"]), "--out", str(tmp_path / "x.png")])
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "fdi/statistics" in err and "every_epoch" in err
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("detector", ["mvt", "glt"])
def test_fast_statistics_bytes_are_rosbags_bytes(detector: str) -> None:
    """The hand-written CDR of fdi/statistics is what rosbags serializes, byte for byte."""
    engine = FdiEngine(config(detector=detector))
    rng = np.random.default_rng(3)
    for j in range(60):
        res = engine.step_array(T0_NS + j * 5_000_000 + 7, rng.normal(0.0, SIGMA, 6))
    statuses = statistics_statuses(engine.config, "fdi_node", res)
    assert len(statuses) == 1 + 22 + (detector == "glt")
    odd = [(3, "é", "", "x" * 7, [("", "ü" * 3), ("ab", "")]), (0, "", "", "", [])]
    for sts in (statuses, odd, []):
        ref = TYPESTORE.serialize_cdr(diagnostic_array(res.stamp_ns, sts), DIAGNOSTIC_ARRAY_TYPE)
        assert encode_diagnostic_array(res.stamp_ns, sts) == bytes(ref)


def test_plot_a_glr_run_shows_the_glr_statistic(tmp_path: Path) -> None:
    """A bag replayed with detector glr: plot reads the GLR statistic and threshold of
    every epoch from fdi/statistics and draws them on the detection panel."""
    cfg = fdi_config_from_file(PARAMS).replaced(detector="glr")
    out = tmp_path / "glr"
    replay(BAG, cfg, output=out, statistics="every_epoch")
    run = plot.load_run(out, truth_bag=BAG)
    assert run.detector == "glr" and len(run.glr) == len(run.hypotheses["all"].stamps)
    G = np.array([g for _, g, _ in run.glr])
    h = {round(th, 6) for _, _, th in run.glr}
    assert len(h) >= 1 and G.max() > max(h)  # the faults alarm it
    png = plot.plot_run(run, tmp_path / "glr.png")
    assert png.stat().st_size > 10_000
