"""evaluate's claim (c) at thresholds calibrated by Monte Carlo (tools/calibrated.py, issue
16), on one condition and few runs: its machinery and the facts it rests on."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.tools import calibrated as cal
from skewed_imu_fdi.tools.evaluate_report import calibrated_section
from skewed_imu_fdi.tools.evaluate_settings import Settings

SETTINGS = Settings(seed=3)
#: the evaluate defaults (seed 0), as `--startup-alarms` runs them
SETTINGS0 = Settings()
OFF = cal.Condition("dodecahedron6", "paper errors", "off")
METHODS = ("potter+glt", "optimal_robust+mvt", "optimal_robust+mvt, per-direction widening")


@pytest.fixture(scope="module")
def result() -> dict[str, Any]:
    return cal.calibrated(SETTINGS, cal_runs=24, mdf_runs=3, jobs=2, progress=False,
                          conds=[OFF], methods=METHODS)


def test_every_method_has_its_threshold_rate_and_mdf_per_sensor(result: dict[str, Any]) -> None:
    assert list(result) == list(METHODS)
    for m in METHODS:
        e = result[m]
        assert e["condition"] == OFF.key
        assert len(e["mdf"]) == 6 and all(v is None or v > 0 for v in e["mdf"])
        assert 0.0 <= e["false_alarm_rate"] < 0.1
        c = e["conditions"][OFF.key]
        base = FdiEngine(cal._config(SETTINGS, OFF, m).replaced(
            threshold_scale=1.0)).bank.thresholds[0]
        assert c["threshold"] == pytest.approx(base * c["threshold_scale"], rel=1e-12)


def test_potter_and_the_full_robust_design_are_the_same_test(result: dict[str, Any]) -> None:
    """A χ² over the whole parity space does not see its basis: the same threshold, rate
    and MDF (to the bisection's tolerance) whatever the design."""
    a, b = result["potter+glt"], result["optimal_robust+mvt"]
    assert a["conditions"][OFF.key]["threshold_scale"] == pytest.approx(
        b["conditions"][OFF.key]["threshold_scale"], rel=1e-6)
    assert a["false_alarm_rate"] == b["false_alarm_rate"]
    np.testing.assert_allclose(a["mdf"], b["mdf"], rtol=0.01)


def test_per_direction_widening_detects_smaller_faults_on_a_turning_array(
        result: dict[str, Any]) -> None:
    """Without compensation the errors grow with the rate: a fixed threshold must cover the
    fastest turn, a widening at each window's own rate need not."""
    plain = np.array(result["potter+glt"]["mdf"], dtype=float)
    widened = np.array(result["optimal_robust+mvt, per-direction widening"]["mdf"], dtype=float)
    assert np.all(widened < 0.5 * plain), (widened, plain)


def test_the_calibrated_scale_is_what_the_engine_decides_at() -> None:
    """The calibration's per-epoch ratio and the engine's decisions agree: at the scale of
    the calibration, run on the calibration's own runs, the engine rejects about as many
    epochs as the ratios say (the glitch gate keeps alarmed epochs out of the window after
    the first, so not exactly)."""
    m = "optimal_robust+mvt, per-direction widening"
    ratios = np.concatenate([cal.ratio_task(SETTINGS, OFF, m, r) for r in range(12)])
    scale = float(np.quantile(ratios, 0.98, method="higher"))
    want = int(np.sum(ratios > scale))
    got = sum(cal.false_alarm_task(SETTINGS, OFF, m, r, scale, stream=cal._CAL)[0]
              for r in range(12))
    assert want >= 10 and 0.5 * want <= got <= 2 * want, (got, want)


def test_the_report_has_the_calibrated_section(result: dict[str, Any]) -> None:
    md = "\n".join(calibrated_section(
        {"calibrated": result, "calibrated_settings": cal.calibrated_settings(24, 3)}))
    assert "## (c), calibrated" in md
    assert f"| {OFF.key} | potter+glt |" in md


def test_conditions_cover_both_arrays_both_error_levels_and_both_filters() -> None:
    keys = {c.key for c in cal.conditions()}
    assert len(keys) == 8 and cal.PRIMARY in keys
    assert cal.method_parameters("optimal_robust+mvt, most robust",
                                 cal.Condition("cone5", "paper errors", "off")
                                 )["parity_dimensions"] == 1


def test_the_cone_s_most_robust_direction_is_refused_and_reported() -> None:
    """The cone's two directions are equally robust at any rate (README): keeping one is
    arbitrary, so the engine refuses it and the comparison says so instead of a figure;
    on the dodecahedron the yaw-designed directions differ and it runs."""
    cone = cal.Condition("cone5", "paper errors", "off")
    why = cal.refused(SETTINGS, cone, "optimal_robust+mvt, most robust")
    assert why is not None and "arbitrary" in why
    assert cal.refused(SETTINGS, OFF, "optimal_robust+mvt, most robust") is None
    out = cal.calibrated(SETTINGS, cal_runs=2, mdf_runs=1, jobs=1, progress=False,
                         conds=[cone], methods=["optimal_robust+mvt, most robust"])
    entry = out["optimal_robust+mvt, most robust"]["conditions"][cone.key]
    assert entry["refused"] == why and "mdf" not in entry
    md = "\n".join(calibrated_section(
        {"calibrated": out, "calibrated_settings": cal.calibrated_settings(2, 1)}))
    assert f"| {cone.key} | optimal_robust+mvt, most robust | - | refused by the engine" in md


def test_the_cli_recomputes_the_comparison_into_an_evaluate_output(
        tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """`python -m skewed_imu_fdi.tools.calibrated --out DIR`: c.calibrated again (here a
    stand-in of the computation, given the recorded settings and the runs asked), the
    other experiments kept, results.md written again; a folder that is not an evaluate
    output is refused in one line."""
    import json
    import shutil
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "docs" / "evaluation" / "results.json"
    shutil.copy(src, tmp_path / "results.json")
    seen: dict[str, Any] = {}

    def fake(settings: Settings, **kw: Any) -> dict[str, Any]:
        seen.update(settings=settings, **kw)
        return {"potter+glt": {"conditions": {}, "mdf": [1.0], "false_alarm_rate": 0.01,
                               "threshold": 2.0, "condition": cal.PRIMARY}}

    monkeypatch.setattr(cal, "calibrated", fake)
    monkeypatch.setattr("skewed_imu_fdi.tools.evaluate_report.calibrated_section",
                        lambda r: ["## (c), calibrated", ""])
    assert cal.main(["--out", str(tmp_path), "--calibration-runs", "7", "--quiet"]) == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    before = json.loads(src.read_text())
    assert seen["cal_runs"] == 7 and seen["settings"].calibration_runs == 7
    assert seen["settings"].sigma == before["settings"]["sigma"]
    assert seen["mdf_runs"] == before["settings"]["calibrated_mdf_runs"]
    assert doc["c"]["calibrated"]["potter+glt"]["threshold"] == 2.0
    assert doc["c"]["calibrated_settings"]["calibration_runs"] == 7
    assert doc["d"] == before["d"] and doc["c"]["mdf"] == before["c"]["mdf"]
    assert "## (c), calibrated" in (tmp_path / "results.md").read_text()
    (tmp_path / "results.json").write_text("{}")
    with pytest.raises(SystemExit):
        cal.main(["--out", str(tmp_path), "--quiet"])


def test_the_start_up_is_quiet_at_ten_times_the_misalignment() -> None:
    """README, 'Compensation': the engine deciding from its first epoch at its own
    thresholds, the array turning. Run 0 at ten times the misalignment alarmed and excluded
    a healthy gyro while the filter's updates left spurious information along the
    directions parity cannot see (163 of 300 runs alarmed); now the start-up is quiet but
    for a few runs (5 of 300) that alarm within the first 0.3–0.6 s, such as run 204 (no
    exclusion) and run 243 (one)."""
    paper = cal.Condition("dodecahedron6", "paper errors", "calibrating")
    x10 = cal.Condition("dodecahedron6", "10x misalignment", "calibrating")
    m = "optimal_robust+mvt"
    for cond in (paper, x10):
        assert [cal.startup_task(SETTINGS0, cond, m, r) for r in range(3)] == \
            [(False, False)] * 3
    assert cal.startup_task(SETTINGS0, x10, m, 204) == (True, False)
    rows = {r["condition"]: r for r in cal.startup_alarms(SETTINGS0, 2, jobs=2)}
    assert set(rows) == {c.key for c in cal.conditions() if c.compensation != "off"}
    assert all((r["alarmed"], r["excluded"]) == (0, 0) for r in rows.values())


def test_a_run_that_alarms_without_the_fault_is_left_out_of_the_mdf(
        result: dict[str, Any]) -> None:
    """At a threshold every healthy epoch exceeds, a run's 'detection' owes nothing to the
    fault: it is left out (NaN), not counted as a detection of size 0; at the calibrated
    scale the same run gives a positive size."""
    import math
    m = "potter+glt"
    assert math.isnan(cal.mdf_task(SETTINGS, OFF, m, 0, 0, 1e-9))
    scale = result[m]["conditions"][OFF.key]["threshold_scale"]
    assert cal.mdf_task(SETTINGS, OFF, m, 0, 0, scale) > 0
    assert len(result[m]["conditions"][OFF.key]["mdf_runs_left_out"]) == 6


#: the cells of the committed results.json that miss issue 16's factor of 2, as (condition,
#: method or "max / min", rate or ratio): none since the second-order term joined the parity
#: noise (28 of 28 cells, 8 of 8 conditions; before it the cone at ten times the
#: misalignment while calibrating missed, per-direction widening at 0.0049, 2.41 times)
KNOWN_MISSES: list[tuple[str, str, float]] = []


def test_the_recorded_false_alarm_rates_agree_within_a_factor_of_two() -> None:
    """Issue 16's 'what must hold', on the committed docs/evaluation/results.json: in every
    condition each method's measured false-alarm rate is within a factor of 2 of the target
    and of every other method's, but for KNOWN_MISSES, which are listed exactly: a rerun
    that misses elsewhere fails here, and so does one that meets them (update the list)."""
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "evaluation" / "results.json"
    doc = json.loads(path.read_text())["c"]
    target = doc["calibrated_settings"]["target_false_alarm_rate"]
    assert target == cal.TARGET_FALSE_ALARM
    misses = []
    for cond in cal.conditions():
        rates = {m: e["conditions"][cond.key]["false_alarm_rate"]
                 for m, e in doc["calibrated"].items()
                 if "refused" not in e["conditions"][cond.key]}
        assert len(rates) >= 3, cond.key
        for m, r in rates.items():
            if not target / 2 <= r <= 2 * target:
                misses.append((cond.key, m, r))
        if max(rates.values()) > 2 * min(rates.values()):
            misses.append((cond.key, "max / min", max(rates.values()) / min(rates.values())))
    assert [(c, m) for c, m, _ in misses] == [(c, m) for c, m, _ in KNOWN_MISSES], misses
    np.testing.assert_allclose([r for *_, r in misses], [r for *_, r in KNOWN_MISSES],
                               rtol=0.01)


def test_a_start_up_that_has_not_learnt_its_errors_alarms_through_the_whole_horizon() -> None:
    """Why the rates need many runs: on the cone with the paper's errors about one run in
    a hundred reaches the onset with its filter's estimates off (3 of the first 300
    validation runs: 115, 224 and 291). Run 224 (its scale factors drawn at 2.2 and 1.8 σ):
    its filter's innovation grows from 0.75 s, when the yaw rate crosses zero, its updates
    freeze as suspicious and its test stays over the χ² threshold itself through the whole
    horizon (3.6–6.3 times); the calibration's first runs stay below half of it."""
    cond = cal.Condition("cone5", "paper errors", "calibrating")
    m = "optimal_robust+mvt"
    bad = np.array(cal.ratio_task(SETTINGS0, cond, m, 224, stream=cal._VAL))
    assert bad.size == SETTINGS0.horizon
    assert bad.min() > 3.0
    good = np.array([cal.ratio_task(SETTINGS0, cond, m, r) for r in range(3)])
    assert good.max() < 0.5
