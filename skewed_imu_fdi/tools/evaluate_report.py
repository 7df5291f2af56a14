"""evaluate's results.md and figures, from the results document (results.json) that
`evaluate.evaluate` makes; `write_outputs` writes them all."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .evaluate_isolation import summary_lines
from .evaluate_settings import (
    COMP_OFF,
    DEG,
    EXPERIMENTS,
    GLT_NAME,
    ISOLATION_METHODS,
    MVT_NAME,
    SEQUENTIAL_KEYS,
    Settings,
)


def _e(x: float | None) -> str:
    return "—" if x is None else f"{x:.3g}"


def _r(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def markdown(doc: dict[str, Any]) -> str:
    """results.md: the tables, ready to paste in the README."""
    st = doc["settings"]
    sig = st["sigma"]
    lines = [
        "# FDI evaluation: the paper's experiments (a)–(e)",
        "",
        f"Monte Carlo over the engine: {st['runs']} runs per sensor (seed {st['seed']}), "
        f"{st['rate_hz']:g} Hz, window k = {st['window']}, per-epoch false-alarm probability "
        f"α = {st['false_alarm']:g} (window and snapshot tests α/2 each), noise σ = {sig:g} rad/s "
        f"({sig * DEG:.3g} °/s). MDF: the smallest bias step detected (isolation MDF: correctly "
        f"isolated) within {st['horizon_samples']} samples ({st['horizon_windows']:g} windows) "
        f"after its onset with probability {st['detection_probability']:g}, found by bisection "
        "per run with common random numbers. Limit: b_min = (z_{α'/2} + z_β) σ / √(k(1 − A_jj)) "
        f"with α' = α/2 = {st['window_test_false_alarm']:g} (the window test's share), "
        f"β = {1 - st['detection_probability']:.2g}. Ratio: MDF / limit.",
        "",
        f"Reproduce: `{command(doc)}` (any `--jobs`: the same numbers).",
        "",
    ]
    for key in ("a", "b", "c"):
        if key in doc:
            lines += _mdf_section(key, doc[key])
    if "calibrated" in doc.get("c", {}):
        lines += calibrated_section(doc["c"])
    for key in ("d", "e"):
        if key in doc:
            lines += _isolation_section(key, doc[key])
    seq = [doc[k] for k in SEQUENTIAL_KEYS.values() if k in doc]
    if seq:
        lines += _sequential_section(seq)
    if "g" in doc:
        lines += ["", *summary_lines(doc["g"])]
    return "\n".join(lines) + "\n"


def calibrated_section(r: dict[str, Any]) -> list[str]:
    """(c) with every method's threshold calibrated by Monte Carlo to the same false-alarm
    rate: per condition, the measured rate and the MDF per sensor."""
    cal, st = r["calibrated"], r["calibrated_settings"]
    methods = list(cal)
    motion = st["motion"]
    lines = [
        "## (c), calibrated: every method at the same false-alarm rate under the errors", "",
        f"Thresholds calibrated by Monte Carlo to {st['target_false_alarm_rate']:g} false "
        f"alarms per epoch ({st['calibration_runs']} healthy runs per method and condition, "
        f"{st['calibration_runs'] * st['off_runs_factor']} without compensation; the rate "
        "measured on as many others), then the MDF per sensor over "
        f"{st['mdf_runs']} runs per sensor (a run that alarms without the fault in its "
        "horizon left out: `mdf_runs_left_out`), fault at "
        f"{st['onset_s']:g} s; the array turning "
        f"(amplitudes {motion['amplitude']} rad/s at {motion['frequency']} Hz). Compensation "
        "'calibrating': on, the fault while its filter is still calibrating. MDF in rad/s "
        "(inf: not detected below 256 times the physical limit widened by the error priors "
        "without compensation, 65536 times the limit with it).", "",
        "| condition | method | false alarms / epoch | within 2 × of the target and of the "
        "others | threshold | MDF per sensor |",
        "|---|---|---|---|---|---|",
    ]
    target = st["target_false_alarm_rate"]
    held = total = 0
    for cond in cal[methods[0]]["conditions"]:
        run = [m for m in methods if "refused" not in cal[m]["conditions"][cond]]
        rates = [cal[m]["conditions"][cond]["false_alarm_rate"] for m in run]
        for m in methods:
            if m not in run:  # the engine refuses it there (its message's first sentence)
                reason = cal[m]["conditions"][cond]["refused"].split(", so ")[0]
                lines.append(f"| {cond} | {m} | - | refused by the engine: {reason} | - | - |")
        for m, rate in zip(run, rates, strict=True):
            e = cal[m]["conditions"][cond]
            ok = target / 2 <= rate <= 2 * target and all(
                rate <= 2 * o and o <= 2 * rate for o in rates)
            held, total = held + ok, total + 1
            mdf = ", ".join("inf" if v is None else f"{v:.3g}" for v in e["mdf"])
            lines.append(f"| {cond} | {m} | {rate:.2g} | {'yes' if ok else 'no'} | "
                         f"{e['threshold']:.4g} | {mdf} |")
    lines += ["", f"False-alarm rates within a factor of 2 of the target and of every other "
              f"method of their condition: {held} of {total} (methods the engine refuses "
              "are not run)."]
    primary = cal[methods[0]]["condition"]
    paper = r.get("paper_mdf_deg_s", {})
    if primary.startswith("dodecahedron6") and paper:
        lines += ["", f"{primary}, in °/s, beside the paper's (c):", "",
                  "| sensor | " + " | ".join(methods) + " | " +
                  " | ".join(f"paper {m}" for m in paper) + " |",
                  "|---" * (1 + len(methods) + len(paper)) + "|"]
        for i, sid in enumerate(r["sensor_ids"]):
            ours = ["inf" if cal[m]["mdf"][i] is None else f"{cal[m]['mdf'][i] * DEG:.2g}"
                    for m in methods]
            theirs = [f"{paper[m][i]:.2g}" for m in paper]
            lines.append(f"| {sid} | " + " | ".join(ours + theirs) + " |")
    return lines + [""]


def _mdf_section(key: str, r: dict[str, Any]) -> list[str]:
    """Experiments (a)–(c): the minimum detectable and isolable faults against the limits,
    the paper's numbers, and the detection delay where it was measured."""
    lines: list[str] = []
    ids = r["sensor_ids"]
    methods = [m for m in r["mdf"] if m != "limit"]
    lines += [f"## ({key}) {r['title']}", ""]
    if r["sensor_errors"]:
        lines += [
            f"Sensor errors drawn per run: misalignment 1σ "
            f"{r['sensor_errors']['misalignment_stddev']:.5g} rad, scale factor 1σ "
            f"{r['sensor_errors']['scale_factor_stddev']:g}, bias 1σ "
            f"{r['sensor_errors']['bias_stddev']:.5g} rad/s; fault at "
            f"{r['fault_start_s']:g} s (after the compensation filter's start-up).", ""]
    head = ["sensor", "1 − A_jj", "limit"] + [f"{m} (ratio)" for m in methods]
    lines += ["Minimum detectable faults (detection within the horizon), rad/s:", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for j, sid in enumerate(ids):
        row = [sid, f"{r['fault_visibility'][j]:.3f}", _e(r["mdf"]["limit"][j])]
        row += [f"{_e(r['mdf'][m][j])} ({_r(r['ratio'][m][j])})" for m in methods]
        lines.append("| " + " | ".join(row) + " |")
    head = ["sensor", "weakest 1 − A⁽⁻ⁱ⁾_jj", "isolation limit"] + [
        f"{m} (ratio)" for m in methods]
    lines += ["", "Isolation MDF (the engine's `isolated` event names the sensor within the "
              "horizon), rad/s, beside the limit of the weakest leave-one-out test that "
              "must reject for MVT to isolate it:", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for j, sid in enumerate(ids):
        row = [sid, f"{r['isolation_visibility'][j]:.3f}",
               _e(r["isolation_mdf"]["limit"][j])]
        row += [f"{_e(r['isolation_mdf'][m][j])} ({_r(r['isolation_ratio'][m][j])})"
                for m in methods]
        lines.append("| " + " | ".join(row) + " |")
    fa = [f"{m}: {100 * v:.0f} %" for m, v in r["false_alarm_before_fault"].items() if v]
    if fa:
        lines += ["", "False alarm before the fault (runs): " + "; ".join(fa) + ". Those "
                  "runs have no MDF (— where all do)."]
    paper = r["paper_mdf_deg_s"]
    head2 = ["sensor", "limit"] + [f"{m}" for m in methods if COMP_OFF not in m] + [
        f"paper {m}" for m in paper]
    lines += ["", "The same in °/s, beside the paper's numbers:", "",
              "| " + " | ".join(head2) + " |", "|" + "---|" * len(head2)]
    for j, sid in enumerate(ids):
        row = [sid, _deg(r["mdf"]["limit"][j])]
        row += [_deg(r["mdf"][m][j]) for m in methods if COMP_OFF not in m]
        row += [f"{paper[m][j]:.2g}" for m in paper]
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    if "delay" in r:
        lines += _delay_table(r["delay"])
    return lines


def _delay_table(d: dict[str, Any]) -> list[str]:
    """The detection delay against Lorden's bound, per fault size."""
    lines = [f"### Detection delay, bias step on {d['sensor']} ({d['detector']})", "",
             f"Mean delay in samples (including the detecting one) against Lorden's "
             f"bound ln(ARL₀)/KL, KL = b²(1 − A_jj)/(2σ²), ARL₀ = 1/α = "
             f"{d['arl0_samples']:.3g} samples; runs without detection within "
             f"{d['cap_samples']} samples are left out of the mean.", "",
             "| size (σ) | size (rad/s) | mean delay | median | Lorden bound | "
             "detected |", "|---|---|---|---|---|---|"]
    for i, s in enumerate(d["sizes_sigma"]):
        lines.append(
            f"| {s:g} | {_e(d['sizes'][i])} | {_e(d['mean_delay_samples'][i])} | "
            f"{_e(d['median_delay_samples'][i])} | {_e(d['lorden_bound_samples'][i])} | "
            f"{100 * d['detected_fraction'][i]:.0f} % |")
    lines.append("")
    return lines


def _isolation_section(key: str, r: dict[str, Any]) -> list[str]:
    """Experiments (d) and (e): one seeded run and the outcome rates of every method."""
    mags = ", ".join(f"{s} {m:.4g} rad/s ({ms:g}σ)" for s, m, ms in
                     zip(r["faulty"], r["magnitudes"], r["magnitudes_sigma"], strict=True))
    lines = [f"## ({key}) {r['title']}", "",
              f"Bias steps at {r['fault_start_s']:g} s: {mags}. One seeded run "
              f"(isolated: the first `isolated` event within the horizon), and the outcome "
              f"over {r['runs']} runs at the end of the horizon:", "",
              "| method | isolated (run 0) | after samples | correct | wrong | ambiguous | "
              "other | first isolation over the runs |", "|---|---|---|---|---|---|---|---|"]
    for m in ISOLATION_METHODS:
        o = r["outcome_rates"][m]
        other = o["incomplete"] + o["undecided"] + o["missed"]
        lines.append(
            f"| {m} | {', '.join(r['isolated'][m]) or 'none'} | "
            f"{r['isolated_after_samples'].get(m, '—')} | {100 * o['correct']:.0f} % | "
            f"{100 * o['wrong']:.0f} % | {100 * o['ambiguous']:.0f} % | {100 * other:.0f} % | "
            + ", ".join(f"{s} ×{c}" for s, c in r["first_isolated_counts"][m].items())
            + " |")
    if r["glt_dfi"]:
        k = "k = window" if r["glt_dfi_test"] == "window" else "k = 1, the snapshot test"
        lines += ["", f"GLT's isolation functions at its isolation epoch ({k}): DFI_j = "
                  "k (v_jᵀp̄)²/(σ² v_jᵀv_j), and (v_jᵀp̄)²/(v_jᵀv_j) in (°/s)² beside the "
                  "paper's:", "", "| sensor | DFI | (°/s)² | paper (°/s)² |",
                  "|---|---|---|---|"]
        for j, sid in enumerate(r["sensor_ids"]):
            lines.append(f"| {sid} | {_e(r['glt_dfi'][j])} | "
                         f"{_e(r['glt_dfi_deg2_s2'][j])} | {r['paper_dfi'][j]:.3g} |")
    lines.append("")
    return lines


def _sequential_section(rs: list[dict[str, Any]]) -> list[str]:
    """Experiment (f): every detector's measured ARL₀, its delays and Lorden's bound at it,
    per array, and a reading of them."""
    r0 = rs[0]
    lines = [
        "## (f) Sequential detection: ARL₀ and delay against Lorden's bound", "",
        f"Every detector at the per-epoch false-alarm probability α = "
        f"{r0['false_alarm_probability']:g} (mvt, glt: window and snapshot tests α/2 each; "
        f"glr: glr_arl0 = 0, its GLR set for ARL₀ = 1/α = {r0['stated_arl0_samples']:.3g} "
        "epochs), no sensor errors, (a)'s "
        f"motion, {r0['runs']} runs. ARL₀: the mean run length of healthy runs from the "
        "engine's start up to and including its first `detected` event; a run without one "
        f"by {r0['arl0_cap_samples']} epochs is censored and counts {r0['arl0_cap_samples']} "
        "(so the mean can only be too short). 90 % interval: the exponential one, "
        "2Σx / χ²₀.₉₅,₀.₀₅(2n), on the same lengths. Delays: a bias step b = size·σ on "
        f"{r0['sensor']} at {r0['fault_start_s']:g} s, in samples of fault seen up to and "
        "including the first `detected` event (isolation: the first `isolated` event naming "
        f"{r0['sensor']}); a run without one within {r0['horizon_samples']} samples is "
        "counted apart (missed, not isolated), not in the mean, and a run with a false alarm "
        "before the onset is left out. Bound: Lorden's ln(ARL₀)/KL, KL = b²(1 − A_jj)/(2σ²), "
        "at the detector's measured ARL₀; ratio: mean delay / bound.", ""]
    for r in rs:
        lines += _sequential_tables(r)
    lines += ["Reading: " + " ".join(_sequential_reading(r) for r in rs), ""]
    return lines


def _sequential_tables(r: dict[str, Any]) -> list[str]:
    """(f) on one array: the ARL₀ table, the delay table, the isolation table."""
    ms = r["methods"]
    names = list(ms)
    lines = [f"### (f) {r['geometry']}: {r['sensor']}, 1 − A_jj = {r['fault_visibility']:.3g}",
             "", "| detector | ARL₀ (samples) | 90 % interval | censored runs | false alarm "
             "before the onset (runs) |", "|---|---|---|---|---|"]
    for m in names:
        x = ms[m]
        lo, hi = x["arl0_interval_90"]
        lines.append(f"| {m} | {_e(x['arl0_samples'])} | [{_e(lo)}, {_e(hi)}] | "
                     f"{x['arl0_censored_runs']} of {r['runs']} | "
                     f"{x['false_alarm_before_onset']} |")
    head = ["size (σ)"] + [f"{m}: {c}" for m in names for c in ("delay", "bound", "ratio")]
    lines += ["", "Mean detection delay (samples), Lorden's bound at the measured ARL₀ and "
              "their ratio:", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, size in enumerate(r["sizes_sigma"]):
        row = [f"{size:g}"]
        for m in names:
            x = ms[m]
            row += [_e(x["mean_delay_samples"][i]), _e(x["lorden_bound_samples"][i]),
                    _r(x["delay_to_bound"][i])]
        lines.append("| " + " | ".join(row) + " |")
    head = ["size (σ)"] + [f"{m}: isolation delay (not isolated, wrong first)" for m in names]
    lines += ["", f"Mean isolation delay (samples; runs not isolated within "
              f"{r['horizon_samples']} samples, runs isolating a healthy sensor first):", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, size in enumerate(r["sizes_sigma"]):
        row = [f"{size:g}"] + [
            f"{_e(ms[m]['mean_isolation_delay_samples'][i])} "
            f"({ms[m]['not_isolated_runs'][i]}, {ms[m]['wrong_isolation_runs'][i]})"
            for m in names]
        lines.append("| " + " | ".join(row) + " |")
    missed = [f"{m} at {s:g}σ: {n}" for m in names
              for s, n in zip(r["sizes_sigma"], ms[m]["missed_runs"], strict=True) if n]
    lines += ["", "Runs without detection within the horizon: " + ("; ".join(missed) or
                                                                     "none") + ".", ""]
    return lines


def _span(xs: list[float | None]) -> str:
    v = [x for x in xs if x is not None]
    return f"{min(v):.2f}–{max(v):.2f}" if v else "—"


def _sequential_reading(r: dict[str, Any]) -> str:
    """One array's part of the reading: the ARL₀s against the stated one, the ratios to
    the bound, where glr is faster than mvt, what did not isolate."""
    ms = r["methods"]
    sizes = r["sizes_sigma"]
    arl = ", ".join(f"{m} {_e(x['arl0_samples'])}" for m, x in ms.items())
    ratios = "; ".join(f"{m} {_span(x['delay_to_bound'])}" for m, x in ms.items())
    glr, mvt = ms.get("glr"), ms.get("mvt")
    faster = ""
    if glr is not None and mvt is not None:
        at = [f"{s:g}" for s, g, v in zip(sizes, glr["mean_delay_samples"],
                                          mvt["mean_delay_samples"], strict=True)
              if g is not None and v is not None and g < v]
        faster = (f" glr detects faster than mvt at {', '.join(at)} σ." if at else
                  " glr is nowhere faster than mvt.")
    below = [m for m, x in ms.items() if x["arl0_samples"] is not None
             and x["arl0_samples"] < r["stated_arl0_samples"]]
    lost = ", ".join(f"{m} {sum(x['not_isolated_runs'])}" for m, x in ms.items())
    return (f"On {r['geometry']} the measured ARL₀ is {arl} samples (stated 1/α = "
            f"{r['stated_arl0_samples']:.3g}"
            + (f"; below it: {', '.join(below)}" if below else "")
            + f"); mean delay / bound over the sizes: {ratios}.{faster} Where the bound is "
            "below one sample the ratio only counts the first sample a detector must see. "
            f"Runs (over all sizes) without isolating {r['sensor']} within the horizon: "
            f"{lost}.")


def command(doc: dict[str, Any]) -> str:
    """The evaluate command line that makes `doc` (options at their defaults left out)."""
    st = doc["settings"]
    default = Settings()
    args = ["evaluate"]
    exps = [k for k in EXPERIMENTS if k in doc]
    if exps != list(EXPERIMENTS):
        args += ["--experiments", ",".join(exps)]
    args += ["--runs", str(st["runs"]), "--seed", str(st["seed"])]
    for opt, field in (("--rate", "rate_hz"), ("--window", "window"),
                       ("--false-alarm", "false_alarm"),
                       ("--detection-probability", "detection_probability"),
                       ("--horizon", "horizon_windows"),
                       ("--sequential-false-alarm", "sequential_false_alarm"),
                       ("--arl0-cap", "arl0_cap_factor"),
                       ("--calibration-runs", "calibration_runs"),
                       ("--calibrated-mdf-runs", "calibrated_mdf_runs")):
        if st[field] != getattr(default, field):
            args += [opt, f"{st[field]:g}"]
    return " ".join(args + ["--out", "DIR"])


def _deg(x: float | None) -> str:
    return "—" if x is None else f"{x * DEG:.2g}"


def figures(doc: dict[str, Any], out: Path) -> list[Path]:
    """PNG figures (matplotlib, Agg backend): the MDFs and the delay of (a)–(c), the
    isolation probabilities and curves of (d) and (e)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        path = out / name
        fig.savefig(path, dpi=110, bbox_inches="tight", metadata={"Software": None})
        plt.close(fig)
        written.append(path)

    for key in ("a", "b", "c"):
        if key in doc:
            save(_mdf_figure(plt, doc, key), f"mdf_{key}.png")
            if "delay" in doc[key]:
                save(_delay_figure(plt, doc, doc[key]["delay"]), "delay.png")
    cases = [k for k in ("d", "e") if k in doc]
    if cases:
        save(_isolation_probability_figure(plt, doc, cases), "isolation_probability.png")
        for key in cases:
            save(_isolation_curves_figure(plt, key, doc[key]), f"isolation_curves_{key}.png")
    seq = [doc[k] for k in SEQUENTIAL_KEYS.values() if k in doc]
    if seq:
        save(_sequential_figure(plt, doc, seq), "delay_f.png")
    return written


def _mdf_figure(plt: Any, doc: dict[str, Any], key: str) -> Any:
    """Detection and isolation MDFs per sensor beside their limits, in σ."""
    sig = doc["settings"]["sigma"]
    r = doc[key]
    methods = [m for m in r["mdf"] if m != "limit" and COMP_OFF not in m]
    ids = r["sensor_ids"]
    x = np.arange(len(ids))
    bars = [("limit", r["mdf"]["limit"], "0.6", ""),
            ("isolation limit", r["isolation_mdf"]["limit"], "0.8", "//")]
    colors = ["tab:blue", "tab:orange"]
    for m, c in zip(methods, colors, strict=False):
        bars.append((f"{m}: detection", r["mdf"][m], c, ""))
        bars.append((f"{m}: isolation", r["isolation_mdf"][m], c, "//"))
    w = 0.8 / len(bars)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (label, vals, c, hatch) in enumerate(bars):
        v = [np.nan if y is None else y / sig for y in vals]
        ax.bar(x - 0.4 + (i + 0.5) * w, v, w, label=label, color=c, hatch=hatch,
               edgecolor="k", linewidth=0.5, alpha=0.9 if not hatch else 0.5)
    ax.set_xticks(x, ids)
    ax.set_ylabel("minimum detectable bias step (σ)")
    ax.set_title(f"({key}) {r['title']}", fontsize=10)
    sec = ax.secondary_yaxis("right", functions=(lambda y: y * sig, lambda y: y / sig))
    sec.set_ylabel("rad/s")
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.grid(axis="y", alpha=0.3)
    return fig


def _delay_figure(plt: Any, doc: dict[str, Any], d: dict[str, Any]) -> Any:
    """The detection delay against Lorden's bound."""
    sig = doc["settings"]["sigma"]
    s = np.array(d["sizes_sigma"])
    fig, ax = plt.subplots(figsize=(6, 4))
    mean = [np.nan if v is None else v for v in d["mean_delay_samples"]]
    ax.loglog(s, mean, "o-", label="engine: mean delay")
    ax.loglog(s, [np.nan if v is None else v for v in d["median_delay_samples"]], "x:",
              label="engine: median delay")
    ax.loglog(s, d["lorden_bound_samples"], "k--", label="Lorden: ln(ARL₀)/KL")
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_xlabel(f"bias step on {d['sensor']} (σ = {sig:.3g} rad/s)")
    ax.set_ylabel("detection delay (samples)")
    ax.set_title(f"detection delay at α = {doc['settings']['false_alarm']:g} per epoch",
                 fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _sequential_figure(plt: Any, doc: dict[str, Any], rs: list[dict[str, Any]]) -> Any:
    """(f): every detector's mean detection delay against the size, beside Lorden's bound
    at its measured ARL₀, one panel per array."""
    fig, axes = plt.subplots(1, len(rs), figsize=(6 * len(rs), 4), squeeze=False)
    # mvt and glt detect with the same test: glt's hollow markers show it under mvt's
    styles = (("o-", "tab:blue", 7), ("s:", "tab:orange", 10), ("^-", "tab:green", 7))
    for ax, r in zip(axes[0], rs, strict=True):
        s = np.array(r["sizes_sigma"])
        for i, (m, x) in enumerate(r["methods"].items()):
            st, c, ms = styles[i % len(styles)]
            ax.loglog(s, [np.nan if v is None else v for v in x["mean_delay_samples"]], st,
                      color=c, ms=ms, mfc="none" if i == 1 else c,
                      label=f"{m}: mean delay (ARL₀ {_e(x['arl0_samples'])})")
            ax.loglog(s, [np.nan if v is None else v for v in x["lorden_bound_samples"]],
                      "--", color=c, lw=1, label=f"{m}: Lorden ln(ARL₀)/KL")
        ax.axhline(1.0, color="0.5", lw=0.8)
        ax.set_xticks(s, [f"{v:g}" for v in s])
        ax.xaxis.set_minor_locator(plt.NullLocator())
        ax.set_xlabel(f"bias step on {r['sensor']} (σ)")
        ax.set_ylabel("detection delay (samples)")
        ax.set_title(f"(f) {r['geometry']}, α = {r['false_alarm_probability']:g} per epoch",
                     fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"sequential detection: mean delay over {rs[0]['runs']} runs against "
                 f"Lorden's bound at each detector's measured ARL₀", fontsize=10)
    return fig


def _isolation_probability_figure(plt: Any, doc: dict[str, Any], cases: list[str]) -> Any:
    """Correct, wrong and ambiguous isolation against the fault size, GLT and MVT."""
    fig, axes = plt.subplots(1, len(cases), figsize=(6 * len(cases), 4), squeeze=False)
    for ax, key in zip(axes[0], cases, strict=True):
        r = doc[key]
        c = r["isolation_curve"]
        s = np.array(c["sizes_sigma"])
        for m, ls in zip(ISOLATION_METHODS, ("--", "-", ":"), strict=True):
            for o, col in (("correct", "tab:green"), ("wrong", "tab:red"),
                           ("ambiguous", "tab:purple")):
                ax.semilogx(s, c[m][o], ls, color=col, marker=".", label=f"{m}: {o}")
        ax.set_xlabel("bias step on " + r["faulty"][0] + " (σ)" + (
            f", {r['faulty'][1]} at {r['magnitudes_sigma'][1] / r['magnitudes_sigma'][0]:g}×"
            if len(r["faulty"]) > 1 else ""))
        ax.set_ylabel("probability within the horizon")
        ax.set_title(f"({key}) isolation of {' and '.join(r['faulty'])} (dashed: "
                     f"{GLT_NAME}, solid: {MVT_NAME}, dotted: glr)", fontsize=9)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def _isolation_curves_figure(plt: Any, key: str, r: dict[str, Any]) -> Any:
    """MVT's statistics around the fault's onset (the paper's figures 1–4)."""
    cv = r["curves"]
    t = np.array(cv["t"])
    faulty = "+".join(r["faulty"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, blind in zip(axes, (True, False), strict=True):
        for h, y in zip(cv["hypotheses"], cv["statistics"], strict=True):
            if (h == faulty) == blind:
                ax.semilogy(t, np.maximum(y, 1e-3), lw=1, label=f"without {h}")
        ax.axhline(cv["threshold"], color="k", ls="--", lw=1, label="threshold")
        ax.axvline(0.0, color="r", lw=0.8)
        ax.set_xlabel("time after the fault's onset (s)")
        ax.set_title(("tests blind to the faulty sensors (not including the fault)"
                      if blind else "tests including the fault"), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2 if not blind else 1)
    axes[0].set_ylabel("MVT statistic k‖P_S r̄‖²/σ²")
    fig.suptitle(f"({key}) MVT isolation curves, {r['title']} (the paper's figures "
                 f"{'1–2' if key == 'd' else '3–4'})", fontsize=10)
    return fig


def write_outputs(doc: dict[str, Any], out: Path, with_figures: bool = True) -> list[Path]:
    """results.json, results.md and (with_figures) the PNGs in `out`; the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    (out / "results.md").write_text(markdown(doc))
    written = [out / "results.json", out / "results.md"]
    if with_figures:
        written += figures(doc, out)
    return written
