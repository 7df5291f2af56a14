"""compensation_report: what the compensation filter (paper section 4) buys, on the scenario
files of config/scenarios with sensor errors, and what the field conditions cost (a
benchmark, not a test).

    python -m skewed_imu_fdi.tools.compensation_report [--minutes M] [--jobs J] [--json FILE]
        [--no-field]

For each scenario, with compensation, without (and no widening), and without but each
parity direction widened by the error priors (parity_widening per_direction: what
compensation off does by default): the healthy run (its faults removed, M
minutes) gives the calibration time, the alarms raised, the healthy gyros wrongly excluded
and the share of epochs (once calibrated) whose window statistic exceeds its threshold;
the scenario as written (with its fault) gives the detection and isolation delay and what
was isolated. Then the field conditions of tools/field.py (still starts, one axis first, the
real recordings, 30 minutes of drift and its constant-bias twin) at ten times the paper's
misalignment: alarms, the faults' isolation delays and the cost in sensitivity, the
window test's MDF factor before and after the motion changes and at the end. Prints
markdown tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from ..cli.common import ConfigError, check_writable, fail
from ..cli.replay import fdi_config_from_file
from ..cli.simulate import load_scenario
from ..core.config import first_paragraph
from ..core.engine import FdiEngine
from ..io.threads import one_blas_thread
from . import field
from .demo import config_dir

PROG = "compensation_report"
SCENARIOS = ("paper_dodecahedron6", "paper_cone5", "maneuvering_dodecahedron6",
             "maneuvering_cone5", "maneuvering_recording_dodecahedron6",
             "still_start_dodecahedron6", "drift_dodecahedron6",
             "maneuvering_ardrone_dodecahedron6")
#: field conditions at ten times the paper's misalignment, with the constant-bias twin of
#: the drift run: (geometry, errors, motion)
FIELD_CASES = [(g, "x10", m) for g in ("dodecahedron6", "cone5", "random7")
               for m in (*field.MOTIONS, *field.REFERENCES)]


#: the report's modes: the engine's settings and the table's label
MODES: dict[str, tuple[dict[str, str], str]] = {
    "auto": ({"compensation": "auto"}, "on"),
    "off": ({"compensation": "off", "parity_widening": "max_eigenvalue"}, "off"),
    "off_widened": ({"compensation": "off", "parity_widening": "per_direction"},
                    "off, widened per direction (the default off)"),
}


def run_case(path: str, compensation: str, healthy: bool, minutes: float) -> dict[str, Any]:
    """One run of the engine over a scenario in one of MODES; the figures of the report."""
    scenario, _ = load_scenario(path)
    if healthy:
        scenario = dataclasses.replace(scenario, faults=(), duration=60.0 * minutes)
    base = fdi_config_from_file(path)
    config = base.replaced(**MODES[compensation][0])
    sim = scenario.run()
    stamps = scenario.stamps_ns(sim.t)
    engine = FdiEngine(config)
    exceed = tested = 0
    for j, m in enumerate(sim.readings):
        bank = engine.bank  # the hypotheses this epoch is tested with
        res = engine.step_array(int(stamps[j]), m)
        if res.statistics is not None and res.statistics.size and not engine.calibrating:
            tested += 1
            exceed += bool(res.statistics[0] > bank.thresholds[0])
    faulty = {f.sensor for f in scenario.faults}
    start = scenario.start_time + min((f.start for f in scenario.faults), default=0.0)
    events = [e.to_json() for e in engine.events]
    first = {k: next((e["stamp"] - start for e in events if e["kind"] == k), None)
             for k in ("detected", "isolated")}
    return {
        "scenario": Path(path).stem,
        "compensation": compensation,
        "healthy": healthy,
        "duration": scenario.duration,
        "calibrated": None if engine.calibrated_at is None
        else engine.calibrated_at[0] / 1e9 - scenario.start_time,
        "alarms": sum(1 for e in events if e["kind"] == "detected"),
        "wrongly_excluded": sorted(set(engine.excluded_ids) - faulty),
        "excluded": engine.excluded_ids,
        "exceed_share": exceed / tested if tested else 0.0,
        "detection_delay": first["detected"],
        "isolation_delay": first["isolated"],
    }


def _fmt_delay(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{1e3 * x:.0f} ms" if x >= 0 else f"{-x:.2f} s before the fault"


def table(rows: list[dict[str, Any]]) -> str:
    out = ["| scenario | compensation | calibrated after | healthy run: alarms / healthy gyros "
           "excluded / epochs over threshold | with its fault: isolated (delay) |",
           "| --- | --- | --- | --- | --- |"]
    by = {(r["scenario"], r["compensation"], r["healthy"]): r for r in rows}
    for name in dict.fromkeys(r["scenario"] for r in rows):
        for comp in MODES:
            if (name, comp, True) not in by:
                continue
            h, f = by[(name, comp, True)], by[(name, comp, False)]
            cal = "-" if h["calibrated"] is None else f"{h['calibrated']:.2f} s"
            wrong = ", ".join(h["wrongly_excluded"]) or "none"
            iso = ", ".join(f["excluded"]) or "nothing"
            if f["wrongly_excluded"]:
                iso += " (WRONG)"
            out.append(
                f"| {name} | {MODES[comp][1]} | {cal} | {h['alarms']} in "
                f"{h['duration'] / 60:g} min / {wrong} / {100 * h['exceed_share']:.3g} % | "
                f"{iso} ({_fmt_delay(f['isolation_delay'])}) |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--minutes", type=float, default=10.0, help="healthy run length (10)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON here")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS),
                    help="scenario names in config/scenarios, comma separated")
    ap.add_argument("--no-field", action="store_true", help="leave out the field conditions")
    ap.add_argument("--modes", default=",".join(MODES),
                    help="comma separated: auto (compensation on), off (off, no widening), "
                         "off_widened (off, each direction widened by the priors: what "
                         "compensation off does by default)")
    args = ap.parse_args(argv)
    if args.json:
        try:  # before the computation
            check_writable(args.json, "--json")
        except ConfigError as exc:
            fail(PROG, str(exc))
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not modes or any(m not in MODES for m in modes):
        ap.error(f"--modes: expected some of {', '.join(MODES)}")
    folder = config_dir() / "scenarios"
    cases = [(str(folder / f"{name}.yaml"), comp, healthy, args.minutes)
             for name in args.scenarios.split(",") for comp in modes
             for healthy in (True, False)]
    fields = [] if args.no_field else FIELD_CASES
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        field_rows = pool.map(field.run_field_task, *zip(*fields, strict=True)) if fields \
            else []
        rows = list(pool.map(run_case, *zip(*cases, strict=True)))
        field_rows = [c for r in field_rows for c in r]
    print(table(rows))
    if field_rows:
        print()
        print(field.format_field(field_rows))
    if args.json:
        args.json.write_text(json.dumps({"scenarios": rows, "field": field_rows}, indent=2)
                             + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
