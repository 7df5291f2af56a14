"""The fault campaign's report (`campaign`): its rows, pass table, sequences, summary and
the physical limits it was judged against."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

from ..core.fdi_config import DetectionSettings
from .campaign_plan import CONDITIONS, KINDS, MUST_DETECT
from .limits import detection_limit
from .montecarlo import (
    GEOMETRIES,
    PAPER_NOISE,
    build_geometry,
)

# ---------------------------------------------------------------------------- reporting
ROW_KEYS = ("kind", "geometry", "condition")


def rows_of(cases: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per fault type x geometry x condition."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for c in cases:
        groups.setdefault(tuple(c[k] for k in ROW_KEYS), []).append(c)
    order = {k: i for i, k in enumerate(KINDS)}
    gorder = {k: i for i, k in enumerate(GEOMETRIES)}
    corder = {k: i for i, k in enumerate(CONDITIONS)}
    rows = []
    for key in sorted(groups, key=lambda k: (order[k[0]], gorder[k[1]], corder[k[2]])):
        cs = groups[key]
        delays = [c["detection_delay"] for c in cs if c["detection_delay"] is not None]
        nees = [c["nees_mean"] for c in cs if c["nees_mean"] is not None]
        rows.append({
            **dict(zip(ROW_KEYS, key, strict=True)), "expect": cs[0]["expect"],
            "cases": len(cs), "detected": sum(c["detected"] for c in cs),
            "correct": sum(c["correct"] for c in cs),
            "wrong_isolations": sum(c["wrong_isolations"] for c in cs),
            "missed": sum(c["missed"] for c in cs),
            "false_alarms": sum(c["false_alarms"] > 0 for c in cs),
            "median_delay": statistics.median(delays) if delays else None,
            "max_nees": max(nees) if nees else None,
            "failed": sum(not c["passed"] for c in cs),
        })
    return rows


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    head = ("| fault | geometry | errors | cases | detected | correctly isolated | "
            "wrong isolations | missed | median detection delay (ms) | "
            "max rate NEES | false alarms | pass |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            f"| {r['kind']} | {r['geometry']} | {r['condition']} | {r['cases']} | "
            f"{r['detected']} | {r['correct']}{'' if r['expect'] == 'isolate' else '*'} | "
            f"{r['wrong_isolations']} | {r['missed']} | "
            f"{_fmt(None if r['median_delay'] is None else 1e3 * r['median_delay'], '.0f')} | "
            f"{_fmt(r['max_nees'], '.2f')} | {r['false_alarms']} | "
            f"{'yes' if not r['failed'] else 'NO (' + str(r['failed']) + ')'} |")
    lines.append("")
    lines.append("Missed: not detected at or above 1.5 x the MDF, or not isolated at or above "
                 "1.5 x the isolation limit (sizeless faults: either). `*` dropout, glitch, "
                 "late: 'correctly isolated' counts cases where nothing was excluded (and, for "
                 "dropout and late, nothing detected; for late, every late message rejected). "
                 "Max rate NEES: the largest per-case mean over the epochs after the exclusion "
                 "(about 3 when the covariance is right). False alarms: cases with an event "
                 "before the fault.")
    return "\n".join(lines)


def format_sequences(seqs: Sequence[dict[str, Any]]) -> str:
    lines = ["| geometry | errors | order | exclusion delays (ms) | modes ok | three-gyro "
             "NEES | rate below three | wrong | pass |", "|" + "---|" * 9]
    for s in seqs:
        delays = ", ".join(_fmt(None if st["delay"] is None else 1e3 * st["delay"], ".0f")
                           for st in s["steps"])
        lines.append(
            f"| {s['geometry']} | {s['condition']} | {' '.join(x[5:] for x in s['order'])} | "
            f"{delays} | {'yes' if s['modes'] == s['expected_modes'] else 'NO'} | "
            f"{_fmt(s['three_gyro_nees_mean'], '.2f')} | {s['rate_epochs_below_three']} | "
            f"{s['wrong_isolations']} | {'yes' if s['passed'] else 'NO'} |")
    return "\n".join(lines)


def summary_of(cases: Sequence[dict[str, Any]], seqs: Sequence[dict[str, Any]],
               fields: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    healthy = [f for f in fields if f["case"] == "healthy"]
    faulty = [f for f in fields if f["case"] != "healthy"]
    return {
        "field_cases": len(fields), "field_passed": sum(f["passed"] for f in fields),
        "field_false_alarms": sum(f["alarms"] for f in healthy),
        "field_healthy_excluded": sum(len(f["excluded"]) for f in healthy),
        "field_wrong_isolations": sum(len(f["wrong"]) for f in faulty),
        "field_missed": sum(f.get("must_isolate", True) and (
            f["isolation_delay"] is None or f["isolation_delay"] > f["bound"]) for f in faulty),
        "cases": len(cases), "passed": sum(c["passed"] for c in cases),
        "wrong_isolations": sum(c["wrong_isolations"] for c in cases),
        "missed_above_mdf": sum(c["missed"] for c in cases),
        "cases_with_false_alarms": sum(c["false_alarms"] > 0 for c in cases),
        "sequences": len(seqs), "sequences_passed": sum(s["passed"] for s in seqs),
        "sequence_wrong_isolations": sum(s["wrong_isolations"] for s in seqs),
    }


def passed(s: dict[str, Any]) -> bool:
    """Every case, sequence and field case of a summary passed."""
    return s["passed"] == s["cases"] and s["sequences_passed"] == s["sequences"] and \
        s.get("field_passed", 0) == s.get("field_cases", 0)


def format_summary(s: dict[str, Any], seconds: float) -> str:
    ok = passed(s)
    return (f"{'PASS' if ok else 'FAIL'}: {s['passed']}/{s['cases']} cases passed, "
            f"{s['wrong_isolations']} wrong isolations, {s['missed_above_mdf']} missed (at or "
            f"above {MUST_DETECT:g} x the MDF or the isolation limit), "
            f"{s['cases_with_false_alarms']} with false alarms; "
            f"sequences {s['sequences_passed']}/{s['sequences']} passed "
            f"({s['sequence_wrong_isolations']} wrong isolations); field "
            f"{s['field_passed']}/{s['field_cases']} passed ({s['field_false_alarms']} false "
            f"alarms, {s['field_healthy_excluded']} healthy gyros excluded, "
            f"{s['field_wrong_isolations']} wrong isolations, {s['field_missed']} missed); "
            + (f"{s['refused']} geometry x condition or field runs refused by the "
               "configuration, not run; " if s.get("refused") else "")
            + f"{seconds:.0f} s")


def limits() -> dict[str, Any]:
    """Per geometry and condition: 1 - A_jj and the k = 50 and k = 1 limits per sensor."""
    out: dict[str, Any] = {}
    defaults = DetectionSettings()
    for gname in GEOMETRIES:
        g = build_geometry(gname)
        out[gname] = {"sensor_ids": list(g.sensor_ids),
                      "visibility": [float(v) for v in g.fault_visibility]}
        for cname, cond in CONDITIONS.items():
            if cname == "static":
                continue  # same noise as clean
            out[gname][f"mdf_{cname}"] = [float(x) for x in detection_limit(
                g.H, cond.noise, defaults.window, defaults.false_alarm_probability)]
            out[gname][f"snapshot_limit_{cname}"] = [float(x) for x in detection_limit(
                g.H, cond.noise, 1, defaults.false_alarm_probability)]
    return out


def format_limits(lim: dict[str, Any]) -> str:
    lines = []
    for gname, d in lim.items():
        vis = ", ".join(f"{v:.3f}" for v in d["visibility"])
        mdf = ", ".join(f"{x / PAPER_NOISE:.2f}" for x in d["mdf_clean"])
        lines.append(f"{gname}: 1 - A_jj = {vis}; MDF (k = 50) in sigma = {mdf}")
    return "\n".join(lines)


