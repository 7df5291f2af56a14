"""evaluate's experiment (g), isolation correctness: its runs, its cells and its report."""

from __future__ import annotations

import pytest

from skewed_imu_fdi.tools import evaluate_isolation as g
from skewed_imu_fdi.tools.evaluate import evaluate
from skewed_imu_fdi.tools.evaluate_report import markdown
from skewed_imu_fdi.tools.evaluate_settings import Settings
from skewed_imu_fdi.tools.montecarlo import build_geometry


def test_a_double_fault_run_judges_both_rules_on_the_same_readings() -> None:
    s = Settings(runs=1)
    # dodecahedron, gyros 1 and 2 (the first pair), 5 sigma with a drawn ratio
    out = g.run_cell(s, "dodecahedron6", 2, 5.0, 0)
    assert out["faulty"] == [0, 1]
    for m in g.G_METHODS:
        r = out[m]
        assert set(r) == {"wrong", "full", "delay", "checked", "outside", "unseen",
                          "unseen_outside"}
        assert r["checked"] > 0 and 0 <= r["outside"] <= r["checked"]
        assert r["unseen"] == 0  # both faults begin together: none is a later one
        assert (r["delay"] is None) == (not r["full"])
    assert not out["consistent_sets"]["wrong"]


def test_sequential_faults_only_on_arrays_of_eight_or_more() -> None:
    assert g.fault_counts("random7") == (1, 2)
    assert g.fault_counts("random8") == (1, 2, 3)
    assert build_geometry("random10").n == 10
    out = g.run_cell(Settings(runs=1), "random8", 3, g.G_SEQUENTIAL_SIZE, 0)
    assert len(out["faulty"]) == 3
    assert not out["consistent_sets"]["wrong"]


def test_the_predicted_single_delay_follows_the_separation() -> None:
    s = Settings()
    assert g.predicted_single_delay(s, "cone5", 5.0) is None  # pairs not in scope
    d5 = g.predicted_single_delay(s, "dodecahedron6", 5.0)
    d10 = g.predicted_single_delay(s, "dodecahedron6", 10.0)
    assert d5 is not None and d10 is not None and d10 < d5
    # the worse separated random array takes longer at the same size
    assert g.predicted_single_delay(s, "random7", 5.0) > d5


def test_results_json_and_md_carry_every_cell(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(g, "G_GEOMETRIES", ("dodecahedron6", "cone5"))
    monkeypatch.setattr(g, "G_SIZES", (8.0,))
    doc = evaluate(Settings(runs=2), ["g"], jobs=1, progress=False)
    cells = doc["g"]["cells"]
    assert [(c["geometry"], c["faults"]) for c in cells] == [
        ("dodecahedron6", 1), ("dodecahedron6", 2), ("cone5", 1), ("cone5", 2)]
    assert [c["in_scope"] for c in cells] == [True, True, True, False]
    for c in cells:
        assert set(c["methods"]) == {"before", "consistent_sets"}
        for r in c["methods"].values():
            assert r["runs"] == 2
            for key in ("wrong_exclusion_rate", "fully_isolated_rate",
                        "mean_isolation_delay_samples", "rate_error_outside_bound_rate"):
                assert key in r
    assert doc["g"]["totals"]["consistent_sets"]["double_fault_episodes"] == 2
    assert cells[0]["worst_pair_separation_sin"] == pytest.approx(0.526, abs=1e-3)
    md = markdown(doc)
    assert "## (g) isolation correctness" in md and "cone5 (beyond)" in md


def test_outside_limit_is_the_binomial_tail_of_a_right_ellipsoid() -> None:
    # 100,000 epochs: a right covariance shows above 1.1 % with probability below 1e-3
    assert 0.0100 < g.outside_limit(100_000) < 0.0111
    assert g.outside_limit(1_000) > g.outside_limit(100_000)


def test_a_later_fault_is_unseen_until_the_fdi_sees_it() -> None:
    s = Settings(runs=2)
    row = g.run_cell(s, "random8", 3, 20.0, 1)  # a ramp run: a later onset is seen late
    r = row["consistent_sets"]
    assert r["unseen"] > 0 and r["checked"] > 0
    # before a fault is seen its error is in the rate: far more often outside the ellipsoid
    assert r["unseen_outside"] / r["unseen"] > 5 * max(r["outside"] / r["checked"], 0.01)
    summary = g._summary([r])
    assert summary["unseen_fault_epochs"] == r["unseen"]
    assert summary["rate_error_outside_bound_limit"] > 0.01
