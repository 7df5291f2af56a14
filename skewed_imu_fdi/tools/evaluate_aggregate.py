"""What evaluate's runs add up to: per experiment the MDF quantiles with their confidence
intervals, the detection delays, the isolation outcomes, the sequential detector's ARL₀ and
delay against Lorden's bound (the tables and figures of `evaluate_report`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

from .evaluate_settings import (
    CASE_FAULT_START,
    CASE_GEOMETRY,
    CASES,
    DEG,
    DELAY_CAP_WINDOWS,
    DELAY_SIZES,
    ISOLATION_METHODS,
    ISOLATION_SIZES,
    MDF_EXPERIMENTS,
    OUTCOMES,
    PAPER_DFI,
    PAPER_ERRORS,
    PAPER_MDF_DEG,
    SEQUENTIAL_METHODS,
    SEQUENTIAL_SENSOR,
    SEQUENTIAL_SIZES,
    Settings,
)
from .limits import (
    detection_limit,
    isolation_limit,
    isolation_shares,
    lorden_bound,
    lorden_bound_at,
)
from .montecarlo import build_geometry, quantile_size
from .montecarlo import finite_or_none as _num


def quantile_interval(sizes: Sequence[float], p: float, level: float = 0.9) -> tuple[float, float]:
    """Distribution-free interval of the p-quantile from order statistics (binomial ranks)."""
    s = sorted(sizes)
    n = len(s)
    if not n:
        return math.nan, math.nan
    lo = int(stats.binom.ppf((1 - level) / 2, n, p))
    hi = int(stats.binom.ppf((1 + level) / 2, n, p)) + 1
    return s[max(0, min(n - 1, lo - 1))], s[max(0, min(n - 1, hi - 1))]


def exponential_mean_interval(lengths: Sequence[float], level: float = 0.9
                              ) -> tuple[float, float]:
    """The exact interval of the mean of n exponential run lengths:
    (2Σx / χ²_{(1+level)/2}(2n), 2Σx / χ²_{(1−level)/2}(2n))."""
    n = len(lengths)
    if not n:
        return math.nan, math.nan
    total = 2.0 * float(sum(lengths))
    return (total / float(stats.chi2.ppf((1 + level) / 2, 2 * n)),
            total / float(stats.chi2.ppf((1 - level) / 2, 2 * n)))


def aggregate_mdf(settings: Settings, key: str, rows: dict[tuple[int, int], dict[str, Any]]
                  ) -> dict[str, Any]:
    exp = MDF_EXPERIMENTS[key]
    geom = build_geometry(exp.geometry)
    vis = geom.fault_visibility
    limit = detection_limit(geom.H, *settings.limit_args)
    iso_vis = isolation_shares(geom.H)
    iso_limit = isolation_limit(geom.H, *settings.limit_args)
    p = settings.detection_probability
    names = [name for name, _ in exp.variants]
    mdf: dict[str, list[float | None]] = {}
    iso: dict[str, list[float | None]] = {}
    interval: dict[str, list[list[float | None]]] = {}
    ratio: dict[str, list[float | None]] = {}
    iso_ratio: dict[str, list[float | None]] = {}
    false_alarms: dict[str, float] = {}
    calibrating: dict[str, float] = {}
    for name in names:
        mdf[name], iso[name], interval[name], ratio[name], iso_ratio[name] = [], [], [], [], []
        fa = cal = total = 0
        for s in range(geom.n):
            runs = [rows[(s, r)][name] for r in range(settings.runs)]
            total += len(runs)
            fa += sum(x["false_alarm"] for x in runs)
            cal += sum(bool(x["calibrating"]) for x in runs)
            good = [x for x in runs if not x["false_alarm"]]
            d = quantile_size([x["detection"] for x in good], p)
            i = quantile_size([x["isolation"] for x in good], p)
            mdf[name].append(_num(d))
            iso[name].append(_num(i))
            interval[name].append([_num(v) for v in
                                   quantile_interval([x["detection"] for x in good], p)])
            ratio[name].append(_num(d / limit[s]))
            iso_ratio[name].append(_num(i / iso_limit[s]))
        false_alarms[name] = fa / total
        calibrating[name] = cal / total
    return {
        "title": exp.title,
        "geometry": exp.geometry,
        "sensor_ids": list(geom.sensor_ids),
        "units": "rad/s",
        "sensor_errors": dict(PAPER_ERRORS) if exp.errors else None,
        "fault_start_s": exp.fault_start,
        "runs": settings.runs,
        "fault_visibility": [_num(v) for v in vis],
        "mdf": {**mdf, "limit": [_num(v) for v in limit]},
        "isolation_mdf": {**iso, "limit": [_num(v) for v in iso_limit]},
        "ratio": ratio,
        "isolation_visibility": [_num(v) for v in iso_vis],
        "isolation_ratio": iso_ratio,
        "mdf_interval_90": interval,
        "false_alarm_before_fault": false_alarms,
        "calibrating_at_fault": calibrating,
        "paper_mdf_deg_s": PAPER_MDF_DEG.get(key, {}),
    }


def aggregate_delay(settings: Settings, rows: list[list[int | None]]) -> dict[str, Any]:
    vis = float(build_geometry(CASE_GEOMETRY).fault_visibility[0])
    mean, frac, med = [], [], []
    for i in range(len(DELAY_SIZES)):
        d = [r[i] for r in rows if r[i] is not None]
        frac.append(len(d) / len(rows))
        mean.append(_num(float(np.mean(d))) if d else None)
        med.append(_num(float(np.median(d))) if d else None)
    return {
        "sensor": build_geometry(CASE_GEOMETRY).sensor_ids[0],
        "detector": "optimal_robust+mvt (GLT's detection test is the same)",
        "sizes": [_num(s * settings.sigma) for s in DELAY_SIZES],
        "sizes_sigma": list(DELAY_SIZES),
        "mean_delay_samples": mean,
        "median_delay_samples": med,
        "detected_fraction": frac,
        "cap_samples": DELAY_CAP_WINDOWS * settings.window,
        "lorden_bound_samples": [
            _num(lorden_bound(s * settings.sigma, vis, settings.sigma, settings.false_alarm))
            for s in DELAY_SIZES],
        "arl0_samples": 1.0 / settings.false_alarm,
    }


def aggregate_case(settings: Settings, key: str,
                   rows: list[dict[str, list[tuple[str, tuple[str, ...]]]]],
                   example: dict[str, Any]) -> dict[str, Any]:
    geom = build_geometry(CASE_GEOMETRY)
    sensors, rel = CASES[key]
    sizes = ISOLATION_SIZES[key]
    curve: dict[str, Any] = {"sizes": [_num(s * settings.sigma) for s in sizes],
                             "sizes_sigma": list(sizes)}
    at = sizes.index(rel[0])
    rates: dict[str, dict[str, float]] = {}
    firsts: dict[str, dict[str, int]] = {}
    for name in ISOLATION_METHODS:
        curve[name] = {o: [sum(r[name][i][0] == o for r in rows) / len(rows)
                           for i in range(len(sizes))] for o in OUTCOMES}
        rates[name] = {o: curve[name][o][at] for o in OUTCOMES}
        counts: dict[str, int] = {}
        for r in rows:
            label = "+".join(r[name][at][1]) or "none"
            counts[label] = counts.get(label, 0) + 1
        firsts[name] = dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
    dfi = example.get("dfi", [])
    k = settings.window if example.get("dfi_test") == "window" else 1
    return {
        "title": ("one faulty gyro (sensor 1)" if key == "d"
                  else "gyros 1 and 4 faulty together"),
        "geometry": CASE_GEOMETRY,
        "sensor_ids": list(geom.sensor_ids),
        "units": "rad/s",
        "faulty": list(sensors),
        "magnitudes": [_num(m * settings.sigma) for m in rel],
        "magnitudes_sigma": list(rel),
        "fault_start_s": CASE_FAULT_START,
        "isolated": example["isolated"],
        "isolated_after_samples": {n: v + 1 for n, v in example["isolated_at"].items()},
        "excluded_after_horizon": example["excluded"],
        "glt_dfi": [_num(x) for x in dfi],
        "glt_dfi_test": example.get("dfi_test"),
        "glt_dfi_deg2_s2": [_num(x * settings.sigma**2 / k * DEG**2) for x in dfi],
        "paper_dfi": PAPER_DFI[key],
        "runs": settings.runs,
        "outcome_rates": rates,
        "first_isolated_counts": firsts,
        "isolation_curve": curve,
        "curves": example["curves"],
    }


def arl0_summary(runs: Sequence[tuple[int, bool]]) -> dict[str, Any]:
    """The measured ARL₀ of (run length, censored) pairs: the mean run length, a censored
    run counting its length (the cap: the true mean can only be longer), the exponential
    90 % interval on the same lengths, and how many were censored."""
    lengths = [length for length, _ in runs]
    lo, hi = exponential_mean_interval(lengths)
    return {"arl0_samples": _num(float(np.mean(lengths))) if lengths else None,
            "arl0_interval_90": [_num(lo), _num(hi)],
            "arl0_censored_runs": sum(bool(c) for _, c in runs)}


def _sequential_method(settings: Settings, share: float, arl_runs: list[tuple[int, bool]],
                       rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One method of (f): its measured ARL₀, and per size the mean delays over the runs
    that detected (isolated) within the horizon, how many did not, and Lorden's bound at
    the measured ARL₀."""
    out = arl0_summary(arl_runs)
    arl0 = out["arl0_samples"]
    good = [x for x in rows if not x["false_alarm"]]
    keys = ("mean_delay_samples", "median_delay_samples", "missed_runs",
            "mean_isolation_delay_samples", "not_isolated_runs", "wrong_isolation_runs",
            "lorden_bound_samples", "delay_to_bound")
    cols: dict[str, list[Any]] = {k: [] for k in keys}
    for i, size in enumerate(SEQUENTIAL_SIZES):
        d = [x["detection"][i] for x in good if x["detection"][i] is not None]
        iso = [x["isolation"][i] for x in good if x["isolation"][i] is not None]
        mean = float(np.mean(d)) if d else math.nan
        bound = (lorden_bound_at(size * settings.sigma, share, settings.sigma, arl0)
                 if arl0 else math.nan)
        cols["mean_delay_samples"].append(_num(mean))
        cols["median_delay_samples"].append(_num(float(np.median(d))) if d else None)
        cols["missed_runs"].append(len(good) - len(d))
        cols["mean_isolation_delay_samples"].append(_num(float(np.mean(iso))) if iso else None)
        cols["not_isolated_runs"].append(len(good) - len(iso))
        cols["wrong_isolation_runs"].append(sum(bool(x["wrong"][i]) for x in good))
        cols["lorden_bound_samples"].append(_num(bound))
        cols["delay_to_bound"].append(_num(mean / bound) if bound > 0 else None)
    return {**out, **cols, "false_alarm_before_onset": len(rows) - len(good)}


def aggregate_sequential(settings: Settings, geometry_name: str,
                         arl_rows: list[dict[str, tuple[int, bool]]],
                         rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Experiment (f) on one array: the measured ARL₀ of every method and its delays."""
    geom = build_geometry(geometry_name)
    share = float(geom.fault_visibility[SEQUENTIAL_SENSOR])
    methods = {name: {"parameters": dict(params), **_sequential_method(
        settings, share, [r[name] for r in arl_rows], [r[name] for r in rows])}
        for name, params in SEQUENTIAL_METHODS.items()}
    return {
        "title": f"sequential detection, {geometry_name}, no sensor errors",
        "geometry": geometry_name,
        "sensor_ids": list(geom.sensor_ids),
        "units": "rad/s",
        "sensor": geom.sensor_ids[SEQUENTIAL_SENSOR],
        "fault_visibility": _num(share),
        "false_alarm_probability": settings.sequential_false_alarm,
        "stated_arl0_samples": _num(1.0 / settings.sequential_false_alarm),
        "runs": settings.runs,
        "arl0_cap_samples": settings.arl0_cap,
        "arl0_definition": "mean epochs from the engine's start up to and including the first "
                           "detected event of healthy runs; a run censored at the cap counts "
                           "the cap (an underestimate); interval: exponential, 2 sum / "
                           "chi2_{0.95, 0.05}(2n) on the same lengths",
        "fault_start_s": CASE_FAULT_START,
        "horizon_samples": DELAY_CAP_WINDOWS * settings.window,
        "delay_definition": "samples of fault seen up to and including the first detected "
                            "(isolated naming the faulty sensor) event; runs without one "
                            "within the horizon are counted in missed_runs (not_isolated_"
                            "runs), not in the means; runs with a false alarm before the "
                            "onset are left out",
        "sizes_sigma": list(SEQUENTIAL_SIZES),
        "sizes": [_num(s * settings.sigma) for s in SEQUENTIAL_SIZES],
        "methods": methods,
    }
