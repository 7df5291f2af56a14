"""The fault campaign's quick subset: no wrong isolation, no miss above the limits, every
sequence down to two gyros right, and the JSON it writes (tools/campaign.py).

Rows the engine fails today are xfail(strict=True) with the name of the minimal reproducer
below them (``test_repro_*``): fix the core, and the strict xfail turns into a failure that
says to remove the mark.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from helpers import SIGMA, T0_NS, config, run_sim
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.tools import campaign, campaign_plan, campaign_run, field, limits
from skewed_imu_fdi.tools.montecarlo import build_geometry

#: quick rows that fail today, and why (see the reproducers): none at present
KNOWN_ROWS: dict[tuple[str, ...], str] = {}
KNOWN_SEQUENCES: dict[tuple[str, ...], str] = {}

_TASKS, _SEQS = campaign.plan(quick=True)
ROWS = sorted({(kind, t.geometry, t.condition) for t in _TASKS for kind, _ in t.cases})
SEQS = sorted({(s.geometry, s.condition) for s in _SEQS})


def _param(key: tuple[str, ...], known: dict[tuple[str, ...], str]) -> Any:
    if key in known:
        return pytest.param(*key, marks=pytest.mark.xfail(strict=True, reason=known[key]))
    return pytest.param(*key)


@pytest.fixture(scope="module")
def quick() -> dict[str, Any]:
    return campaign.run_campaign(quick=True, jobs=2, progress=False)


def test_the_quick_subset_covers_every_row_of_the_table() -> None:
    kinds = {k for k, _, _ in ROWS}
    assert kinds == set(campaign.KINDS)
    assert {(g, c) for _, g, c in ROWS} == {(g, c) for g in campaign.GEOMETRIES
                                           for c in campaign.CONDITIONS}
    assert ("stuck", "dodecahedron6", "static") not in ROWS  # physically invisible
    # at or above 1.5 x the limit, and far above it, for every sized kind
    sized = {(k, m) for t in _TASKS for k, m in t.cases if m is not None}
    assert {m for k, m in sized if k == "bias"} == {1.5, 1000.0}
    for g in campaign.GEOMETRIES:  # on every sensor
        n = build_geometry(g).n
        assert sorted(t.sensor for t in _TASKS if t.geometry == g and t.condition == "clean") \
            == list(range(n))


@pytest.mark.parametrize(("kind", "geometry", "condition"),
                         [_param(r, KNOWN_ROWS) for r in ROWS])
def test_row_has_no_wrong_isolation_and_no_miss(quick: dict[str, Any], kind: str,
                                                geometry: str, condition: str) -> None:
    cases = [c for c in quick["cases"]
             if (c["kind"], c["geometry"], c["condition"]) == (kind, geometry, condition)]
    assert cases
    bad = [(c["sensor"], c["multiple"], c["isolated"], c["detection_delay"]) for c in cases
           if c["wrong_isolations"] or c["missed"] or c["false_alarms"] or not c["passed"]]
    assert not bad, bad
    for c in cases:
        if c["must_isolate"]:
            # detected after the fault started, the faulty sensor (only) excluded, and the
            # rate after the exclusion consistent with its covariance (3 for chi-square(3))
            assert c["detection_delay"] >= 0.0
            assert c["isolated"] == [[c["sensor"]]]
            assert c["nees_epochs"] > 0
            if c["nees_epochs"] >= 100:
                assert c["nees_mean"] < 12.0, c
        elif c["expect"] == "ignore":
            assert c["isolated"] == []


@pytest.mark.parametrize(("geometry", "condition"), [_param(s, KNOWN_SEQUENCES) for s in SEQS])
def test_sequence_down_to_two_gyros(quick: dict[str, Any], geometry: str,
                                    condition: str) -> None:
    (seq,) = [s for s in quick["sequences"]
              if (s["geometry"], s["condition"]) == (geometry, condition)]
    assert seq["wrong_isolations"] == 0
    assert [st["ok"] for st in seq["steps"]] == [True] * len(seq["steps"]), seq["steps"]
    assert seq["modes"] == seq["expected_modes"]
    assert seq["modes"][-2:] == ["no_redundancy", "no_rate"]
    assert seq["three_gyro_epochs"] > 300
    assert seq["three_gyro_epochs_with_rate"] == seq["three_gyro_epochs"]
    assert seq["three_gyro_nees_mean"] < 12.0
    assert seq["rate_epochs_below_three"] == 0
    assert seq["passed"]


def test_summary_counts_match_the_cases(quick: dict[str, Any]) -> None:
    s = quick["summary"]
    assert s["cases"] == len(quick["cases"]) == sum(r["cases"] for r in quick["rows"])
    assert s["wrong_isolations"] == sum(c["wrong_isolations"] for c in quick["cases"])
    assert s["missed_above_mdf"] == sum(c["missed"] for c in quick["cases"]) == 0
    assert s["sequences"] == len(SEQS)


def test_json_schema_and_the_printed_table(quick: dict[str, Any], tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(campaign, "run_campaign", lambda *a, **k: quick)
    out = tmp_path / "c.json"
    rc = campaign.main(["--quick", "--json", str(out), "--no-progress"])
    text = capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert rc == (0 if campaign.passed(doc["summary"]) else 1)
    assert doc["command"] == "python -m skewed_imu_fdi.tools.campaign --quick --json " \
        f"{out} --no-progress"
    assert doc["schema"] == campaign.SCHEMA_VERSION and doc["quick"] is True
    assert set(doc) >= {"settings", "limits", "cases", "rows", "sequences", "field", "summary",
                        "seconds"}
    case_types = {"geometry": str, "condition": str, "kind": str, "sensor": str,
                  "expect": str, "detected": bool, "correct": bool, "missed": bool,
                  "wrong_isolations": int, "false_alarms": int, "isolated": list,
                  "nees_epochs": int, "passed": bool, "mdf": float, "isolation_limit": float,
                  "visibility": float, "seed": list, "rejected": int}
    optional = {"multiple": float, "magnitude": float, "detection_delay": float,
                "isolation_delay": float, "nees_mean": float, "nees_max": float}
    for c in doc["cases"]:
        for k, t in case_types.items():
            assert isinstance(c[k], t), (k, c[k])
        for k, t in optional.items():
            assert c[k] is None or isinstance(c[k], t | int), (k, c[k])
        assert c["expect"] in ("isolate", "ignore", "pair")
    for r in doc["rows"]:
        assert set(r) >= {"kind", "geometry", "condition", "cases", "detected", "correct",
                          "wrong_isolations", "missed", "median_delay", "max_nees", "failed"}
    for s in doc["sequences"]:
        assert set(s) >= {"order", "steps", "modes", "expected_modes", "three_gyro_nees_mean",
                          "rate_epochs_below_three", "passed"}
    for g, lim in doc["limits"].items():
        assert len(lim["mdf_clean"]) == len(lim["sensor_ids"]) == len(lim["visibility"]), g
    # the markdown table: a header, one line per row, and the summary line
    assert "| fault | geometry | errors | cases | detected | correctly isolated |" in text
    assert sum(line.startswith("| ") for line in text.splitlines()) >= len(doc["rows"])
    assert text.rstrip().splitlines()[-1].startswith(("PASS: ", "FAIL: "))


FIELD = sorted({(g, e, m) for g, e, m in field.field_tasks(quick=True)})


def test_the_quick_field_subset_covers_every_motion_and_geometry() -> None:
    assert {m for _, _, m in FIELD} == set(field.MOTIONS)
    assert {g for g, _, _ in FIELD} == set(campaign.GEOMETRIES)
    assert ("dodecahedron6", "x10", "drift30") in FIELD


@pytest.mark.parametrize(("geometry", "errors", "motion"), FIELD)
def test_field_case_raises_nothing_healthy_and_isolates_only_the_fault(
        quick: dict[str, Any], geometry: str, errors: str, motion: str) -> None:
    """A still start, a minute about one axis, recorded hand-held and flown motion, 30
    minutes of drifting biases: the healthy run raises nothing and excludes nothing; a 20 σ
    step is isolated within 1 s and a 5 σ/s ramp within 6 s, the faulty gyro and only it."""
    cases = {c["case"]: c for c in quick["field"]
             if (c["geometry"], c["errors"], c["motion"]) == (geometry, errors, motion)}
    assert set(cases) == {"healthy", "step", "ramp"}
    healthy = cases["healthy"]
    assert healthy["events"] == [] and healthy["excluded"] == [], healthy["events"][:3]
    assert healthy["calibrated"] is not None
    # the noise measured from parity is the simulated one (1e-4 rad/s)
    assert healthy["measured_noise"] == pytest.approx(field.NOISE, rel=0.1)
    for name, bound in (("step", 1.0), ("ramp", 6.0)):
        c = cases[name]
        assert c["false_alarms_before"] == 0 and c["wrong"] == [], c["events"][:3]
        assert c["isolation_delay"] is not None and 0.0 <= c["isolation_delay"] <= bound, c
        isolated = [e["sensors"] for e in c["events"] if e["kind"] == "isolated"]
        assert isolated == [[c["sensor"]]]
        assert c["passed"]
    # the cost is reported: the MDF factor is finite, and it settles by the end of the run
    w = healthy["widening"]
    assert w["end_median"] is not None and 1.0 <= w["end_median"] < 1.5


def test_field_summary_counts(quick: dict[str, Any]) -> None:
    s = quick["summary"]
    assert s["field_cases"] == len(quick["field"]) == 3 * len(FIELD)
    assert s["field_passed"] == s["field_cases"]
    assert s["field_false_alarms"] == s["field_healthy_excluded"] == 0
    assert s["field_wrong_isolations"] == s["field_missed"] == 0


def test_limits_follow_design_md() -> None:
    """b_min = (z_{a/2} + z_b) sigma / sqrt(k (1 - A_jj)) with a = 1e-8 / 2, 1 - b = 0.9."""
    from scipy import stats

    geom = build_geometry("dodecahedron6")
    b = limits.detection_limit(geom.H, SIGMA, 50, 1e-8)
    z = stats.norm.isf(2.5e-9) + stats.norm.isf(0.1)
    np.testing.assert_allclose(b, z * SIGMA / np.sqrt(50 * 0.5))
    cone = build_geometry("cone5")
    ratio = limits.isolation_limit(cone.H, 1.0, 50, 1e-8) / \
        limits.detection_limit(cone.H, 1.0, 50, 1e-8)
    np.testing.assert_allclose(ratio, 1.70, atol=0.01)  # neighbours nearly explain a fault


# ----------------------------------------------------------------------- reproducers
def test_repro_a_glitch_burst_is_not_isolated() -> None:
    """A burst of glitch_samples = 3 epochs of 100 sigma is a glitch: never excluded.

    The window clips one epoch's share at sqrt(k thr sigma^2) / glitch_samples, so three
    clipped epochs put the window statistic exactly at its threshold, the noise of the rest
    takes it over about half the time (16 of 20 seeds), and confirm_epochs = 3 then excludes
    the sensor, at the burst's third epoch (seed 1) or later from the window alone (seed 3).
    """
    cfg = config("dodecahedron6")
    readings = run_sim(cfg.geometry, seed=1, duration=2.0).readings.copy()
    readings[300:303, 0] += 100 * SIGMA
    engine = FdiEngine(cfg)
    for j, m in enumerate(readings):
        engine.step_array(T0_NS + j * 5_000_000, m)
    assert engine.excluded_ids == []


def test_repro_no_compensated_rate_below_three_sensors() -> None:
    """With compensation on, once two sensors are left the engine still returns a rate
    (NaN, with a covariance) and the filter overflows; without compensation it returns none."""
    cfg = config("cone5", misalignment_stddev=1e-3)
    readings = run_sim(cfg.geometry, seed=1, duration=1.0).readings.copy()
    readings[100:, :3] = np.nan  # three of five sensors die at 0.5 s
    engine = FdiEngine(cfg)
    with np.errstate(all="ignore"):
        results = [engine.step_array(T0_NS + j * 5_000_000, m) for j, m in enumerate(readings)]
    assert engine.mode == "no_rate"
    assert [r.rate for r in results if r.mode == "no_rate"] == [None] * sum(
        r.mode == "no_rate" for r in results)


def test_the_quick_campaign_passes_with_the_glr_detector_and_detects_sooner(
        quick: dict[str, Any]) -> None:
    """`campaign --quick --detector glr`: every case, sequence and field case passes (no
    wrong isolation, no miss at or above 1.5 x the limit, no false alarm), and the median
    detection delay of a bias at 1.5 x the limit is shorter than MVT's on every array."""
    doc = campaign.run_campaign(quick=True, jobs=2, progress=False, detector="glr")
    assert doc["settings"]["detector"] == "glr" and quick["settings"]["detector"] == "mvt"
    s = doc["summary"]
    assert campaign.passed(s), s
    assert s["wrong_isolations"] == 0 and s["missed_above_mdf"] == 0
    assert s["cases_with_false_alarms"] == 0 and s["field_false_alarms"] == 0
    assert s["sequence_wrong_isolations"] == 0 and s["field_wrong_isolations"] == 0

    def delays(d: dict[str, Any]) -> dict[tuple[str, str], float]:
        by: dict[tuple[str, str], list[float]] = {}
        for c in d["cases"]:
            if c["kind"] == "bias" and c["multiple"] == campaign.MUST_DETECT:
                by.setdefault((c["geometry"], c["condition"]), []).append(c["detection_delay"])
        return {k: float(np.median(v)) for k, v in by.items()}

    mvt, glr = delays(quick), delays(doc)
    assert mvt.keys() == glr.keys() and len(glr) == 9
    assert all(glr[k] < mvt[k] for k in glr), (glr, mvt)


#: the campaign's 'errors' maneuver as design rates: RMS of (2, 1, 0.5) rad/s sinusoids
YAW_RATES = "[1.414, 0.707, 0.354]"


def _reduced(gname: str, condition: str, parity_dimensions: int) -> Any:
    geom = build_geometry(gname)
    cond = campaign.CONDITIONS[condition]
    spec = (f"mvt;parity_dimensions={parity_dimensions};design_rate_stddev={YAW_RATES}"
            if parity_dimensions else "mvt")
    return geom, cond, campaign_plan.engine_config(geom, cond, spec)


def test_sequences_follow_the_limits_of_the_directions_tested() -> None:
    """parity_dimensions keeps fewer directions: a sequence's parity faults go only on
    sensors the kept directions can isolate (share at least MIN_SHARE), sized at 3 x their
    own isolation limit; where none can (one direction: no hypothesis test left), the next
    sensor reads NaN and is excluded as missing. With every direction, as before."""
    geom, cond, full = _reduced("dodecahedron6", "errors", 0)
    order, sizes, over = campaign_run._sequence_order(geom, cond, full, 0, geom.n - 4)
    assert order == [0, 1, 2, 3] and not over and all(b is not None for b in sizes)
    geom, cond, one = _reduced("random7", "errors", 1)
    order, sizes, _ = campaign_run._sequence_order(geom, cond, one, 0, geom.n - 4)
    # one direction (of four with seven sensors, three with six, two with five): nothing
    # isolable, every step NaN
    assert sizes == [None, None, None] and order[:3] == [0, 1, 2]
    geom, cond, two = _reduced("random7", "errors", 2)
    order, sizes, over = campaign_run._sequence_order(geom, cond, two, 0, geom.n - 4)
    shares = limits.design_shares(two, geom.H)[1]
    assert shares[order[0]] >= campaign_plan.MIN_SHARE
    assert {geom.sensor_ids[i] for i in range(order[0])} <= set(over)
    assert all(shares[geom.sensor_ids.index(sid)] < campaign_plan.MIN_SHARE for sid in over[:1])
    iso = limits.design_limits(two, geom.H, cond.noise)[1]
    full_iso = limits.design_limits(campaign_plan.engine_config(geom, cond), geom.H, cond.noise)[1]
    assert sizes[0] == pytest.approx(campaign_plan.SEQUENCE_MULTIPLE * iso[order[0]])
    # two directions see less of the fault than the whole space; they weigh single faults
    # only (two directions isolate one), so their isolation limit need not be the larger
    full = campaign_plan.engine_config(geom, cond)
    assert limits.design_shares(two, geom.H)[0][order[0]] < \
        limits.design_shares(full, geom.H)[0][order[0]]
    assert np.isfinite(iso[order[0]]) and np.isfinite(full_iso[order[0]])


def test_a_configuration_refused_by_the_engine_is_not_run_and_said() -> None:
    """parity_dimensions without error priors (the clean and static conditions) is refused
    by the engine: the campaign leaves those out and says so; refused everywhere (the
    same rate on every axis, and the cone's symmetry), `--set` is refused before anything
    runs."""
    spec = f"mvt;parity_dimensions=2;design_rate_stddev={YAW_RATES}"
    refused = campaign.refusals(spec, quick=True)
    # (the cone has two directions: 2 keeps them all, refused nowhere)
    assert set(refused) == {f"{g}, {c}" for g in ("dodecahedron6", "random7")
                            for c in ("clean", "static")}
    assert all("arbitrary" in why for why in refused.values())
    with pytest.raises(SystemExit):  # one direction: the cone's two are alike too
        campaign.main(["--quick", "--set", "parity_dimensions=1", "--no-progress"])


def test_field_faults_are_owed_isolation_only_above_the_design_s_limit() -> None:
    """With every direction, both field faults are far above the isolation limit on every
    array (so every one must be isolated, as before); a twin of the kept directions
    (isolation limit inf) need not be, nor one below 1.5 x its limit."""
    for gname in campaign.GEOMETRIES:
        geom = build_geometry(gname)
        cfg = field.field_config(geom, "paper", field.MOTIONS["still3"], "mvt")
        iso = limits.design_limits(cfg, geom.H, field.NOISE)[1]
        for fault in field.FAULTS.values():
            assert all(field.must_isolate(fault, float(x)) for x in iso)
            step = fault.sigmas * field.NOISE * (fault.bound if fault.kind == "ramp" else 1)
            assert not field.must_isolate(fault, step / 1.49)
            assert field.must_isolate(fault, step / 1.5)
        assert not field.must_isolate(field.FAULTS["step"], np.inf)
