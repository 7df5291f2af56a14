"""Experiment (g) of evaluate, isolation correctness: does the FDI ever exclude a healthy
gyro, how often does it find every faulty one, how long does it take, and is the rate it
publishes meanwhile right within its own covariance?

Arrays: the dodecahedron, the cone, and seeded random skewed arrays of 7–10 gyros
(`montecarlo.random_array`). Faults, per run: one, two (every sensor pair in turn, the second
magnitude the first's times a ratio drawn uniformly in [−1, 1]) or three in sequence (arrays
of 8 or more: a third of the horizon apart), bias steps on even runs and ramps on odd ones
(a ramp reaches the size one window after its onset), of G_SIZES σ; static, no sensor
errors, the engine's defaults with the detector MVT. Each run goes through both rules:
``before`` (isolation_rule paper: the smallest quiet set) and ``consistent_sets``.

Per method and cell (array, fault count, size): ``runs``; ``wrong_exclusion_rate`` (runs in
which a healthy gyro was excluded); ``fully_isolated_rate`` (every faulty gyro excluded at
the end of the horizon); ``mean_isolation_delay_samples`` (from the onset to the exclusion
of the last faulty gyro, over the fully isolated runs; sequential: from each fault's onset
to its exclusion); ``rate_error_outside_bound_rate`` (epochs from the first detection on,
every fault begun by then seen by the FDI, whose published rate lies outside its own 99 %
covariance ellipsoid; 0.01 is the ellipsoid's own share) beside
``rate_error_outside_bound_limit`` (the share a right covariance exceeds with probability
1e-3 over that many epochs); ``unseen_fault_epochs`` and
``unseen_fault_outside_bound_rate`` (the epochs of a later fault from its onset until the
FDI sees it, by a detection or by naming its sensor: no test has seen it yet, so its
error is in the rate). Beside the single faults, what the array's worst separation of a
gyro from the span of a pair predicts (`predicted_single_delay`).
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from scipy import stats

from ..core.engine import FdiConfig, FdiEngine
from ..core.isolability import pair_separation
from ..core.isolation import look_alpha, next_look
from ..core.parity import potter
from ..core.results import DETECTED, EXCLUDED, ISOLATED, SUSPECT, StepResult
from .evaluate_settings import Settings
from .montecarlo import T0_NS, build_geometry, engine_parameters, run_seed
from .montecarlo import finite_or_none as _num

G_GEOMETRIES = ("dodecahedron6", "cone5", "random7", "random8", "random9", "random10")
G_SIZES = (1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 50.0)
G_METHODS: dict[str, dict[str, str]] = {
    "before": {"isolation_rule": "paper"},
    "consistent_sets": {"isolation_rule": "consistent_sets"},
}
G_ONSET = 200  # epochs before the first fault
G_HORIZON_WINDOWS = 20  # epochs after the onset, in windows
G_SEQUENTIAL_MIN = 8  # arrays of this many gyros or more also get three sequential faults
G_SEQUENTIAL_SIZE = 20.0
NEES_99 = float(stats.chi2.isf(0.01, 3))
OUTSIDE_LEVEL = 1e-3  # the chance that a right covariance shows above outside_limit
_G = 7  # the seed stream of (g)


def fault_counts(geometry_name: str) -> tuple[int, ...]:
    """1 and 2 on every array, 3 (sequential) on arrays of G_SEQUENTIAL_MIN or more."""
    n = build_geometry(geometry_name).n
    return (1, 2, 3) if n >= G_SEQUENTIAL_MIN else (1, 2)


def sizes_for(count: int) -> tuple[float, ...]:
    return (G_SEQUENTIAL_SIZE,) if count == 3 else G_SIZES


def tasks(settings: Settings) -> list[tuple[Any, ...]]:
    """One task per (array, fault count, size, run)."""
    return [("isolation_g", g, c, s, r) for g in G_GEOMETRIES for c in fault_counts(g)
            for s in sizes_for(c) for r in range(settings.runs)]


def _faults(n: int, count: int, run: int, rng: np.random.Generator, horizon: int
            ) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    """The faulty sensors, each one's size factor and onset (epochs) of one run."""
    if count == 1:
        return (run % n,), np.ones(1), np.array([G_ONSET])
    if count == 2:
        pairs = list(itertools.combinations(range(n), 2))
        pair = pairs[run % len(pairs)]
        return pair, np.array([1.0, rng.uniform(-1.0, 1.0)]), np.array([G_ONSET, G_ONSET])
    sensors = tuple(int(i) for i in rng.choice(n, 3, replace=False))
    step = horizon // 3
    return sensors, rng.choice([-1.0, 1.0], 3), G_ONSET + step * np.arange(3)


def run_cell(settings: Settings, geometry_name: str, count: int, size: float, run: int
             ) -> dict[str, Any]:
    """One run of (g): the same readings through each rule of G_METHODS."""
    geom = build_geometry(geometry_name)
    n, sigma, W = geom.n, settings.sigma, settings.window
    horizon = G_HORIZON_WINDOWS * W * (3 if count == 3 else 1)
    item = G_GEOMETRIES.index(geometry_name) * 1000 + count * 100 + \
        sizes_for(count).index(size)
    rng = np.random.default_rng(run_seed(settings.seed, "g", _G, item, run))
    faulty, factors, onsets = _faults(n, count, run, rng, horizon)
    ramp = run % 2 == 1
    epochs = G_ONSET + horizon
    w0 = np.array([1e-5, -2e-5, 4e-5])  # a constant body rate, rad/s
    M = geom.H @ w0 + rng.normal(scale=sigma, size=(epochs, n))
    j = np.arange(epochs)
    for f, a, t0 in zip(faulty, factors, onsets, strict=True):
        shape = np.clip((j - t0 + 1) / W, 0.0, None) if ramp else (j >= t0).astype(float)
        M[:, f] += a * size * sigma * shape
    stamps = T0_NS + j.astype(np.int64) * int(round(1e9 / settings.rate_hz))
    out: dict[str, Any] = {"faulty": list(faulty)}
    for name, params in G_METHODS.items():
        cfg = FdiConfig.from_parameters({**engine_parameters(geom, sigma), "window": W,
                                         "false_alarm_probability": settings.false_alarm,
                                         **params})
        out[name] = _judge(FdiEngine(cfg), stamps, M, w0, faulty, onsets)
    return out


def _judge(engine: FdiEngine, stamps: np.ndarray, M: np.ndarray, w0: np.ndarray,
           faulty: tuple[int, ...], onsets: np.ndarray) -> dict[str, Any]:
    """Feed a run and judge it: wrong exclusion, full isolation, delays, rate errors."""
    block = engine.step_block(stamps, M, statistics=False)
    excluded_at: dict[int, int] = {}
    detected_at = None
    outside = checked = unseen_outside = unseen = 0
    index = {s: i for i, s in enumerate(engine.sensor_ids)}
    seen = [False] * len(faulty)  # each fault: seen by the FDI since its onset
    for r in block.results():
        for e in r.events:
            if e.kind == ISOLATED:
                for s in e.sensors:
                    excluded_at.setdefault(index[s], e.sample)
        if detected_at is None and r.detected:
            detected_at = r.sample
        for q, (f, t0) in enumerate(zip(faulty, onsets, strict=True)):
            seen[q] = seen[q] or (r.sample >= t0 and _sees(r, f, t0))
        if detected_at is not None and r.rate is not None:
            err = r.rate - w0
            out = float(err @ np.linalg.solve(r.rate_covariance, err)) > NEES_99
            if all(s or r.sample < t0 for s, t0 in zip(seen, onsets, strict=True)):
                checked += 1
                outside += out
            else:  # a later fault the FDI has not seen yet
                unseen += 1
                unseen_outside += out
    wrong = sorted(set(engine.excluded) - set(faulty))
    full = set(faulty) <= set(engine.excluded)
    delays = [excluded_at[f] - int(t0) for f, t0 in zip(faulty, onsets, strict=True)
              if f in excluded_at]
    return {"wrong": bool(wrong), "full": full,
            "delay": (max(delays) if len(faulty) < 3 else float(np.mean(delays)))
            if full else None,
            "checked": checked, "outside": outside, "unseen": unseen,
            "unseen_outside": unseen_outside}


def _sees(r: StepResult, f: int, t0: int) -> bool:
    """Whether the FDI has seen a fault on sensor f begun at t0 by this epoch: a detection
    since t0, or f suspected or excluded."""
    return any(e.kind == DETECTED and e.sample >= t0 for e in r.events) or \
        r.states[f] in (SUSPECT, EXCLUDED)


def predicted_single_delay(settings: Settings, geometry_name: str, size: float,
                           isolation_error: float = 1e-3) -> float | None:
    """The samples after detection a single fault of `size` σ on the array's worst separated
    gyro takes until the noncentrality of the pair test that nearly explains it, k size²
    (1 − A_ii) sin², reaches that look's threshold (half the runs later, half sooner);
    None where pairs are not in scope."""
    geom = build_geometry(geometry_name)
    V = potter(geom.H)
    sep = pair_separation(V)
    if not sep:
        return None
    i = int(np.argmin(sep))
    share = float(np.sum(V[:, i] ** 2)) * sep[i] ** 2
    dof = geom.n - 5  # a pair's test
    k, look = 1, 1
    while k < 10**7:
        if k * size * size * share >= stats.chi2.isf(look_alpha(look, isolation_error), dof):
            return float(k)
        k, look = next_look(k), look + 1
    return None


def aggregate(settings: Settings, rows: dict[tuple[Any, ...], dict[str, Any]]
              ) -> dict[str, Any]:
    """results.json's ``g``: per array, fault count and size, per method."""
    cells = []
    for g in G_GEOMETRIES:
        geom = build_geometry(g)
        sep = pair_separation(potter(geom.H))
        for c in fault_counts(g):
            for s in sizes_for(c):
                runs = [rows[("isolation_g", g, c, s, r)] for r in range(settings.runs)]
                cell: dict[str, Any] = {
                    "geometry": g, "gyros": geom.n, "faults": c, "size_sigma": s,
                    "in_scope": c == 1 or geom.n >= 6,
                    "methods": {m: _summary([x[m] for x in runs]) for m in G_METHODS},
                }
                if c == 1:
                    cell["worst_pair_separation_sin"] = _num(min(sep)) if sep else None
                    pred = predicted_single_delay(settings, g, s)
                    cell["predicted_single_delay_samples"] = None if pred is None else \
                        _num(pred)
                cells.append(cell)
    double = [c for c in cells if c["faults"] == 2 and c["in_scope"]]
    totals = {m: {
        "double_fault_episodes": sum(c["methods"][m]["runs"] for c in double),
        "double_fault_wrong_exclusions": sum(c["methods"][m]["wrong_runs"] for c in double),
        "single_and_sequential_wrong_exclusions": sum(
            c["methods"][m]["wrong_runs"] for c in cells if c["faults"] != 2),
    } for m in G_METHODS}
    return {
        "title": "isolation correctness: single, double and sequential faults",
        "runs_per_cell": settings.runs,
        "horizon_samples": G_HORIZON_WINDOWS * settings.window,
        "onset_samples": G_ONSET,
        "methods": {m: dict(p) for m, p in G_METHODS.items()},
        "definitions": __doc__.split("\n\n", 2)[2].strip(),
        "totals": totals,
        "cells": cells,
    }


def _summary(xs: list[dict[str, Any]]) -> dict[str, Any]:
    delays = [x["delay"] for x in xs if x["delay"] is not None]
    checked = sum(x["checked"] for x in xs)
    unseen = sum(x["unseen"] for x in xs)
    return {
        "runs": len(xs),
        "wrong_runs": sum(x["wrong"] for x in xs),
        "wrong_exclusion_rate": _num(sum(x["wrong"] for x in xs) / len(xs)),
        "fully_isolated_rate": _num(sum(x["full"] for x in xs) / len(xs)),
        "mean_isolation_delay_samples": _num(float(np.mean(delays))) if delays else None,
        "rate_epochs_checked": checked,
        "rate_error_outside_bound_rate": _num(sum(x["outside"] for x in xs) / checked)
        if checked else None,
        "rate_error_outside_bound_limit": _num(outside_limit(checked)) if checked else None,
        "unseen_fault_epochs": unseen,
        "unseen_fault_outside_bound_rate": _num(
            sum(x["unseen_outside"] for x in xs) / unseen) if unseen else None,
    }


def outside_limit(epochs: int, level: float = OUTSIDE_LEVEL) -> float:
    """The share of `epochs` independent epochs outside a right 99 % ellipsoid that is
    exceeded with probability `level` (binomial): a cell above it holds rates whose
    covariance is too small."""
    return float(stats.binom.isf(level, epochs, 0.01)) / epochs


def summary_lines(doc: dict[str, Any]) -> list[str]:
    """The (g) lines of results.md: the totals, then a table per cell."""
    lines = ["## (g) isolation correctness", ""]
    for m, t in doc["totals"].items():
        lines.append(f"- {m}: {t['double_fault_wrong_exclusions']} wrong exclusions in "
                     f"{t['double_fault_episodes']} double-fault episodes (arrays of 6 or "
                     f"more); {t['single_and_sequential_wrong_exclusions']} in single and "
                     "sequential ones")
    lines += ["", "| array | faults | size σ | method | wrong | fully isolated | mean delay "
              "| rate outside 99 % (limit) | unseen fault: outside | predicted single delay |",
              "|" + "---|" * 10]
    for c in doc["cells"]:
        for m, r in c["methods"].items():
            pred = c.get("predicted_single_delay_samples")
            lines.append(
                f"| {c['geometry']}{'' if c['in_scope'] else ' (beyond)'} | {c['faults']} "
                f"| {c['size_sigma']:g} | {m} | {r['wrong_exclusion_rate']:.3g} "
                f"| {r['fully_isolated_rate']:.3g} | {_fmt(r['mean_isolation_delay_samples'])} "
                f"| {_fmt(r['rate_error_outside_bound_rate'])} "
                f"({_fmt(r['rate_error_outside_bound_limit'])}) "
                f"| {_fmt(r['unseen_fault_outside_bound_rate'])} | {_fmt(pred)} |")
    return lines


def _fmt(x: float | None) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3g}"
