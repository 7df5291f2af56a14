"""evaluate: the paper's qualitative claims on small, seeded Monte Carlo runs, the physical
limit, results.json's schema and its reproducibility (same seed, any --jobs)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from skewed_imu_fdi.tools import evaluate as ev
from skewed_imu_fdi.tools import montecarlo as mc
from skewed_imu_fdi.tools.evaluate_aggregate import arl0_summary
from skewed_imu_fdi.tools.evaluate_report import write_outputs
from skewed_imu_fdi.tools.evaluate_settings import COMP_OFF, SIGMA
from skewed_imu_fdi.tools.limits import (
    detection_limit,
    isolation_limit,
    isolation_shares,
    lorden_bound,
    lorden_bound_at,
    physical_limit,
)
from skewed_imu_fdi.tools.montecarlo import build_geometry

GLT, MVT, GLR = "potter+glt", "optimal_robust+mvt", "optimal_robust+glr"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def doc() -> dict[str, Any]:
    """(a), (b), (d), (e) with 8 runs per sensor, on two processes."""
    return ev.evaluate(ev.Settings(runs=8, seed=1), ["a", "b", "d", "e"], jobs=2,
                       progress=False)


@pytest.fixture(scope="module")
def doc_c() -> dict[str, Any]:
    """(c), with compensation the slow one: 2 runs per sensor (its calibrated comparison
    is test_calibrated's)."""
    return ev.evaluate(ev.Settings(runs=2, seed=1, calibration_runs=0), ["c"], jobs=2,
                       progress=False)


#: (f) in the tests: the paper's noise at α = 1e-4, 6 runs, healthy runs capped at 0.05/α =
#: 500 epochs (so nearly every one is censored: the ARL₀ is the cap's, cheaply)
F_SETTINGS = ev.Settings(runs=6, seed=1, sequential_false_alarm=1e-4, arl0_cap_factor=0.05)
SEQ_KEYS = ("f", "f_cone5")


@pytest.fixture(scope="module")
def doc_f() -> dict[str, Any]:
    """(f) at F_SETTINGS, on two processes."""
    return ev.evaluate(F_SETTINGS, ["f"], jobs=2, progress=False)


def _arr(xs: list[float | None]) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in xs], dtype=float)


def test_physical_limit_is_designs_formula() -> None:
    s = ev.Settings()
    # window test at alpha/2 = 5e-9 two-sided, beta = 0.1, k = 50, 1 - A_jj = 1/2
    z = stats.norm.isf(5e-9 / 2) + stats.norm.isf(0.1)
    expected = z * SIGMA / math.sqrt(50 * 0.5)
    assert physical_limit(np.array([0.5]), *s.limit_args)[0] == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(1.4262 * SIGMA, rel=1e-3)
    # Lorden: ln(1e8) / (b^2 (1 - A_jj) / (2 sigma^2)) samples
    assert lorden_bound(2 * SIGMA, 0.5, SIGMA, s.false_alarm) == pytest.approx(math.log(1e8))


@pytest.mark.parametrize("key", ["a", "b"])
def test_the_limits_in_results_are_the_limits_modules(doc: dict[str, Any], key: str) -> None:
    """results.json's limits and shares come from tools/limits.py, at evaluate's settings."""
    r = doc[key]
    H = build_geometry(r["geometry"]).H
    args = ev.Settings().limit_args
    np.testing.assert_allclose(_arr(r["mdf"]["limit"]), detection_limit(H, *args), rtol=1e-5)
    np.testing.assert_allclose(_arr(r["isolation_mdf"]["limit"]), isolation_limit(H, *args),
                               rtol=1e-5)
    np.testing.assert_allclose(_arr(r["isolation_visibility"]), isolation_shares(H), rtol=1e-5)
    if key == "a":  # the delay is measured on gyro_1 of the dodecahedron
        d = r["delay"]
        vis = float(build_geometry(r["geometry"]).fault_visibility[0])
        lorden = [lorden_bound(s * SIGMA, vis, SIGMA, args[2]) for s in d["sizes_sigma"]]
        np.testing.assert_allclose(_arr(d["lorden_bound_samples"]), lorden, rtol=1e-5)


def test_bisection_and_quantile() -> None:
    calls: list[float] = []

    def detects(b: float) -> bool:
        calls.append(b)
        return b >= 0.731

    c = ev.critical_size(detects, 1.0)
    assert 0.731 <= c <= 0.731 + mc.BISECTION_TOLERANCE
    assert len(calls) < 15  # bisection, not a grid
    assert ev.critical_size(lambda b: True, 1.0) == 0.0
    assert ev.critical_size(lambda b: False, 1.0) == math.inf
    # the smallest size at which at least 90 % of the runs detect
    sizes = [float(i) for i in range(1, 11)]
    assert mc.quantile_size(sizes, 0.9) == 9.0
    assert mc.quantile_size(sizes, 0.95) == 10.0
    assert mc.quantile_size([*sizes[:9], math.inf], 0.9) == 9.0


@pytest.mark.parametrize("key", ["a", "b"])
def test_without_errors_mvt_detects_as_glt_and_within_the_limit(doc: dict[str, Any],
                                                                 key: str) -> None:
    """(a), (b): MVT's MDF close to GLT's (here the same: both detect with the χ² test on
    the full parity vector, and Potter's basis and the optimal robust one span the same
    space); MVT's MDF within 1.25 times the physical limit for every sensor."""
    r = doc[key]
    limit = _arr(r["mdf"]["limit"])
    glt, mvt = _arr(r["mdf"][GLT]), _arr(r["mdf"][MVT])
    assert np.all(np.isfinite(glt)) and np.all(np.isfinite(mvt))
    np.testing.assert_allclose(mvt, glt, rtol=0.02)
    assert np.all(mvt <= 1.25 * limit), mvt / limit
    # and not absurdly below it: a multi-look horizon gains, but not a factor of two
    assert np.all(mvt >= 0.5 * limit), mvt / limit
    # isolation: GLT names the largest DFI at once, MVT waits for every other test to reject
    giso, miso = _arr(r["isolation_mdf"][GLT]), _arr(r["isolation_mdf"][MVT])
    assert np.all(giso >= 0.98 * glt)
    assert np.mean(miso) > np.mean(giso)
    # ... and is bound by the weakest leave-one-out test that must reject: on the cone that
    # test sees 0.138 of a fault's power, not 0.4, so MVT's isolation MDF is 1.3-1.6 times
    # the detection limit but within 1.25 times its own limit
    iso_limit = _arr(r["isolation_mdf"]["limit"])
    assert np.all(miso <= 1.25 * iso_limit), miso / iso_limit
    assert np.all(iso_limit >= limit)
    assert r["false_alarm_before_fault"] == {GLT: 0.0, MVT: 0.0}


def test_with_errors_compensation_keeps_mdf_and_without_it_false_alarms(
    doc_c: dict[str, Any],
) -> None:
    """(c): the paper claims MVT's MDF below GLT's with sensor errors. In this engine both
    detect with the same test on the compensated parity, so their MDFs are equal; with
    compensation they stay near the physical limit, without it the biases (1σ ≈ 10 noise σ)
    raise a false alarm before any fault."""
    r = doc_c["c"]
    limit = _arr(r["mdf"]["limit"])
    glt, mvt = _arr(r["mdf"][GLT]), _arr(r["mdf"][MVT])
    np.testing.assert_allclose(mvt, glt, rtol=0.02)
    assert np.all(mvt <= 1.5 * limit), mvt / limit
    assert r["false_alarm_before_fault"][GLT] == 0.0
    assert r["false_alarm_before_fault"][MVT] == 0.0
    assert r["calibrating_at_fault"][MVT] == 0.0
    for m in (GLT, MVT):
        off = m + COMP_OFF
        assert r["false_alarm_before_fault"][off] >= 0.9
        assert all(x is None for x in r["mdf"][off])


def test_single_fault_both_isolate(doc: dict[str, Any]) -> None:
    """(d): every method isolates gyro_1; GLT's DFI_1 is the largest; glr in every run."""
    r = doc["d"]
    assert r["faulty"] == ["gyro_1"]
    assert r["isolated"] == {GLT: ["gyro_1"], MVT: ["gyro_1"], GLR: ["gyro_1"]}
    dfi = r["glt_dfi"]
    assert len(dfi) == 6 and int(np.argmax(dfi)) == 0
    for m in (GLT, MVT):
        assert r["outcome_rates"][m]["correct"] >= 0.9
    assert r["outcome_rates"][GLR]["correct"] == 1.0
    assert r["first_isolated_counts"][GLR] == {"gyro_1": r["runs"]}


def test_double_fault_glt_wrong_mvt_right(doc: dict[str, Any]) -> None:
    """(e): GLT's single-fault rule isolates a wrong sensor, MVT isolates the pair. (The
    paper's GLT names gyro_6; on this array DFI_2 and DFI_6 have the same expectation for
    any faults on 1 and 4, so the noise picks gyro_2 or gyro_6.)"""
    r = doc["e"]
    assert r["faulty"] == ["gyro_1", "gyro_4"]
    assert r["isolated"][GLT] in (["gyro_2"], ["gyro_6"])
    assert r["isolated"][MVT] == ["gyro_1", "gyro_4"]
    assert int(np.argmax(r["glt_dfi"])) in (1, 5)
    assert r["outcome_rates"][GLT]["wrong"] >= 0.9
    assert set(r["first_isolated_counts"][GLT]) <= {"gyro_2", "gyro_6"}
    assert r["outcome_rates"][MVT]["correct"] >= 0.9
    assert r["first_isolated_counts"][MVT] == {"gyro_1+gyro_4": r["runs"]}
    # glr: the pair in every run (issue 13), never a healthy gyro
    assert r["isolated"][GLR] == ["gyro_1", "gyro_4"]
    assert r["outcome_rates"][GLR]["correct"] == 1.0
    assert r["first_isolated_counts"][GLR] == {"gyro_1+gyro_4": r["runs"]}
    # the curve: the test blind to both faults stays under its threshold, the others cross
    cv = r["curves"]
    stat = dict(zip(cv["hypotheses"], cv["statistics"], strict=True))
    t = np.array(cv["t"])
    late = t > 0.3
    assert np.all(np.array(stat["gyro_1+gyro_4"])[late] < cv["threshold"])
    assert all(np.all(np.array(v)[late] > cv["threshold"]) for h, v in stat.items()
               if h != "gyro_1+gyro_4")


def test_delay_beside_lorden(doc: dict[str, Any]) -> None:
    d = doc["a"]["delay"]
    mean = _arr(d["mean_delay_samples"])
    bound = _arr(d["lorden_bound_samples"])
    sizes = np.array(d["sizes_sigma"])
    assert d["detected_fraction"] == [1.0] * len(sizes)
    assert np.all(np.diff(mean) <= 1.0)  # bigger faults, shorter delays
    assert np.all(mean >= 1.0)
    # Lorden's bound is asymptotic; from 1.5σ on the engine is clearly above it
    assert np.all(mean[sizes >= 1.5] >= bound[sizes >= 1.5])
    assert mean[-1] == 1.0  # a 20σ step: the snapshot test, at its first sample


def _check_schema(doc: dict[str, Any], keys: list[str]) -> None:
    assert set(keys) <= set(doc)
    for key in keys:
        r = doc[key]
        ids = r["sensor_ids"]
        assert r["units"] == "rad/s"
        assert r["geometry"] in ("dodecahedron6", "cone5")
        assert len(ids) == (5 if r["geometry"] == "cone5" else 6)
        if key in "abc":
            assert {GLT, MVT, "limit"} <= set(r["mdf"])
            for vals in r["mdf"].values():
                assert len(vals) == len(ids)
                assert all(v is None or (isinstance(v, float) and v > 0) for v in vals)
        else:
            assert set(r["faulty"]) <= set(ids)
            assert set(r["isolated"]) == {GLT, MVT, GLR}
            for got in r["isolated"].values():
                assert isinstance(got, list) and set(got) <= set(ids)


def test_results_json_schema_and_files(doc: dict[str, Any], tmp_path: Path) -> None:
    written = write_outputs(doc, tmp_path)
    back = json.loads((tmp_path / "results.json").read_text())
    _check_schema(back, ["a", "b", "d", "e"])
    md = (tmp_path / "results.md").read_text()
    assert "## (a)" in md and "## (e)" in md and "| gyro_1 |" in md
    pngs = [p for p in written if p.suffix == ".png"]
    names = {p.name for p in pngs}
    assert {"mdf_a.png", "mdf_b.png", "delay.png", "isolation_probability.png",
            "isolation_curves_d.png", "isolation_curves_e.png"} <= names
    for p in pngs:
        assert p.read_bytes()[:8] == PNG


def test_same_seed_same_json_whatever_jobs(tmp_path: Path) -> None:
    args = ["--experiments", "b,e", "--runs", "2", "--no-figures", "-q"]
    assert ev.main([*args, "--seed", "5", "--jobs", "1", "--out", str(tmp_path / "j1")]) == 0
    assert ev.main([*args, "--seed", "5", "--jobs", "2", "--out", str(tmp_path / "j2")]) == 0
    assert ev.main([*args, "--seed", "6", "--jobs", "2", "--out", str(tmp_path / "s6")]) == 0
    one = (tmp_path / "j1" / "results.json").read_bytes()
    assert one == (tmp_path / "j2" / "results.json").read_bytes()
    assert one != (tmp_path / "s6" / "results.json").read_bytes()
    _check_schema(json.loads(one), ["b", "e"])
    assert (tmp_path / "j1" / "results.md").read_text() == (
        tmp_path / "j2" / "results.md").read_text()


def test_bad_arguments_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        ev.main(["--experiments", "a,x", "--out", "/tmp/never"])
    assert exc.value.code == 2
    assert "unknown x" in capsys.readouterr().err


# ------------------------------------------------------------- (f) sequential detection
def test_sequential_schema_and_files(doc_f: dict[str, Any], tmp_path: Path) -> None:
    """"f" is the dodecahedron, "f_cone5" the cone, with the same keys; every per-size list
    is parallel to sizes_sigma; results.md has the section, delay_f.png is written."""
    written = write_outputs(doc_f, tmp_path)
    back = json.loads((tmp_path / "results.json").read_text())
    assert {"settings", *SEQ_KEYS} == set(back)
    for key, geometry in zip(SEQ_KEYS, ("dodecahedron6", "cone5"), strict=True):
        r = back[key]
        assert r["geometry"] == geometry
        assert r["sensor_ids"] == list(build_geometry(geometry).sensor_ids)
        assert r["sizes_sigma"] == [1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0]
        assert set(r["methods"]) == {"mvt", "glt", "glr"}
        assert r["methods"]["glr"]["parameters"]["detector"] == "glr"
        n = len(r["sizes_sigma"])
        for x in r["methods"].values():
            assert isinstance(x["arl0_samples"], float) and x["arl0_samples"] > 0
            lo, hi = x["arl0_interval_90"]
            assert 0 < lo < x["arl0_samples"] < hi
            for k in ("mean_delay_samples", "mean_isolation_delay_samples",
                      "lorden_bound_samples", "delay_to_bound", "missed_runs",
                      "not_isolated_runs", "wrong_isolation_runs"):
                assert len(x[k]) == n, k
            assert all(isinstance(v, float) and v >= 1 for v in x["mean_delay_samples"])
            assert x["false_alarm_before_onset"] == 0
    md = (tmp_path / "results.md").read_text()
    assert "## (f) Sequential detection" in md and "### (f) cone5" in md
    assert "| glr |" in md and "Reading: " in md
    assert "--sequential-false-alarm 0.0001" not in md  # the default is left out
    assert "--arl0-cap 0.05" in md
    png = tmp_path / "delay_f.png"
    assert png in written and png.read_bytes()[:8] == PNG


@pytest.mark.parametrize("key", SEQ_KEYS)
def test_sequential_delays_fall_with_size_and_glr_is_faster(doc_f: dict[str, Any],
                                                           key: str) -> None:
    """Bigger steps, shorter delays (common random numbers: every size from the same
    engine state), every run detected within the horizon; glr isolates gyro_1 in every run
    on both arrays, mvt and glt on the dodecahedron (on the cone mvt's weakest
    leave-one-out test sees 0.138 of a 1σ fault and GLT's largest DFI can name a healthy
    gyro: counted, not averaged); mvt and glt detect with the same test (the same delays);
    on the dodecahedron glr's delay is below mvt's from 3σ on wherever mvt needs more than
    two samples, well below at 3σ (the GLR's lag adapts to the fault, mvt's window of 50
    does not), and within half a sample of it where mvt's snapshot test catches the step at
    its first sample or two (8σ: the GLR's lag 1, whose threshold pays for every lag up to
    glr_window, sees a single sensor's direction less often at once than that χ² test)."""
    r = doc_f[key]
    sizes = np.array(r["sizes_sigma"])
    ms = r["methods"]
    none = [0] * len(sizes)
    for name, x in ms.items():
        mean = _arr(x["mean_delay_samples"])
        assert np.all(np.diff(mean) <= 0.5), mean
        assert mean[0] > 3 * mean[-1]
        assert x["missed_runs"] == none
        iso = _arr(x["mean_isolation_delay_samples"])
        assert np.all(iso[np.isfinite(iso)] >= mean[np.isfinite(iso)])
        assert all(0 <= n <= r["runs"] for n in x["not_isolated_runs"])
        assert all(0 <= n <= r["runs"] for n in x["wrong_isolation_runs"])
        if key == "f" or name == "glr":
            assert x["not_isolated_runs"] == none, name
            assert x["wrong_isolation_runs"] == none, name
    assert ms["glt"]["mean_delay_samples"] == ms["mvt"]["mean_delay_samples"]
    if key == "f":
        glr, mvt = _arr(ms["glr"]["mean_delay_samples"]), _arr(ms["mvt"]["mean_delay_samples"])
        at3 = int(np.flatnonzero(sizes == 3.0)[0])
        assert glr[at3] < 0.75 * mvt[at3], (glr, mvt)
        slow = (sizes >= 3) & (mvt > 2.5)
        assert slow.sum() >= 2 and np.all(glr[slow] < mvt[slow]), (glr, mvt)
        assert np.all(glr[sizes >= 3] <= mvt[sizes >= 3] + 0.5), (glr, mvt)


def test_sequential_bound_is_lordens_at_the_measured_arl0(doc_f: dict[str, Any]) -> None:
    """The bound is ln(ARL₀)/KL at the ARL₀ measured for that detector; one value by hand:
    glr on the dodecahedron at 3σ, KL = 9 · 0.5 / 2 = 2.25 per sample."""
    r = doc_f["f"]
    x = r["methods"]["glr"]
    at3 = r["sizes_sigma"].index(3.0)
    assert x["lorden_bound_samples"][at3] == pytest.approx(
        math.log(x["arl0_samples"]) / 2.25, rel=1e-5)
    for key in SEQ_KEYS:
        r = doc_f[key]
        share = float(build_geometry(r["geometry"]).fault_visibility[0])
        for x in r["methods"].values():
            want = [lorden_bound_at(s * SIGMA, share, SIGMA, x["arl0_samples"])
                    for s in r["sizes_sigma"]]
            np.testing.assert_allclose(_arr(x["lorden_bound_samples"]), want, rtol=1e-5)
            np.testing.assert_allclose(_arr(x["delay_to_bound"]),
                                       _arr(x["mean_delay_samples"]) / want, rtol=1e-4)
    # at ARL0 = 1/alpha, the bound is (a)'s
    assert lorden_bound_at(2 * SIGMA, 0.5, SIGMA, 1e8) == lorden_bound(2 * SIGMA, 0.5, SIGMA,
                                                                       1e-8)


def test_censored_healthy_runs_count_the_cap(doc_f: dict[str, Any]) -> None:
    """A healthy run without a detection by the cap counts the cap: the ARL₀ in results is
    the mean of the runs' lengths so counted (arl0_task, rerun here), the censored ones
    counted; the interval the exponential one on the same lengths."""
    cap = F_SETTINGS.arl0_cap
    assert cap == 500
    for key, geometry in zip(SEQ_KEYS, ("dodecahedron6", "cone5"), strict=True):
        rows = [ev.arl0_task(F_SETTINGS, geometry, run) for run in range(F_SETTINGS.runs)]
        for name, x in doc_f[key]["methods"].items():
            runs = [row[name] for row in rows]
            assert all((length == cap) == censored for length, censored in runs)
            assert x["arl0_censored_runs"] == sum(c for _, c in runs) >= 4
            assert x["arl0_samples"] == pytest.approx(np.mean([n for n, _ in runs]))
            assert x["arl0_samples"] <= cap
    # by hand: lengths 100, 200 and a run censored at 300
    got = arl0_summary([(100, False), (300, True), (200, False)])
    assert got["arl0_samples"] == 200.0 and got["arl0_censored_runs"] == 1
    chi = stats.chi2.ppf([0.95, 0.05], 6)  # 12.592, 1.635
    assert got["arl0_interval_90"] == pytest.approx(list(1200.0 / chi), rel=1e-5)
    assert got["arl0_interval_90"] == pytest.approx([95.30, 733.8], rel=1e-3)


def test_a_real_arl0_is_measured_where_false_alarms_are_frequent() -> None:
    """At α = 1e-2 the healthy runs do alarm (none censored at 50/α): the measured ARL₀
    is a mean of real run lengths, its interval about it; mvt and glt alarm together (the
    same detection test, the same readings)."""
    s = ev.Settings(runs=6, seed=2, sequential_false_alarm=1e-2, arl0_cap_factor=50.0)
    rows = [ev.arl0_task(s, "dodecahedron6", run) for run in range(s.runs)]
    for name in ("mvt", "glt", "glr"):
        got = arl0_summary([row[name] for row in rows])
        assert got["arl0_censored_runs"] == 0
        assert 10 < got["arl0_samples"] < s.arl0_cap
    assert [row["mvt"] for row in rows] == [row["glt"] for row in rows]


def test_f_adds_tasks_and_changes_none_of_a_to_e() -> None:
    """(f)'s tasks are its own (seeded by their own stream): (a)–(e)'s work is the same
    with or without it."""
    s = ev.Settings(runs=2)
    without = ev.tasks_for(s, list("abcde"))
    with_f = ev.tasks_for(s, list("abcdef"))
    assert [t for t in with_f if t[0] not in ("arl0", "sequential")] == without
    assert len(with_f) - len(without) == 2 * 2 * s.runs


@pytest.mark.parametrize("rate", [200.0, 1000.0, 333.0, 7.0])
def test_the_stamps_in_bulk_are_the_stamps_one_by_one(rate: float) -> None:
    from types import SimpleNamespace

    from skewed_imu_fdi.tools.evaluate import _stamp, _stamps

    settings = SimpleNamespace(rate_hz=rate)
    got = _stamps(settings, 20_000)
    assert got.dtype == np.int64
    assert got.tolist() == [_stamp(settings, j) for j in range(20_000)]
