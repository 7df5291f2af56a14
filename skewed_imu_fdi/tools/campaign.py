"""campaign: every fault the field knows, on every sensor, from the MDF to large (issue 6).

    python -m skewed_imu_fdi.tools.campaign [--quick] [--jobs J | --scheduler ADDRESS]
        [--detector mvt|glt|glr] [--json FILE] [--no-progress]

Runs `FdiEngine` (the engine `fdi_node` and `replay` call) over seeded simulations and
prints a pass table (markdown, one row per fault type x geometry x condition) and a
summary line. Exit status 0 when every case and every sequence passes, 1 otherwise.

Geometries: the dodecahedron (6), the cone (5) and a seven-sensor random skewed array (the
first draw of ``SeedSequence([7, 7, 0])``, unit normal vectors). Every fault goes on every
sensor of each.

Conditions (200 Hz, engine defaults: window k = 50, false-alarm probability 1e-8):

* ``errors``: tactical-grade gyros, noise 1e-5 rad/s, misalignment 3.1416e-3 rad, scale
  factor 1e-3, bias 3e-5 rad/s (drawn per case), maneuver (2, 1, 0.5) rad/s at
  (0.3, 0.5, 0.7) Hz; compensation on. The filter calibrates in 2-6 s: faults start at 8 s.
* ``clean``: the paper's noise 6.871368e-08 rad/s, no sensor errors, a smaller maneuver
  (0.5, 0.3, 0.2) rad/s at (0.4, 0.3, 0.2) Hz; faults start at 2 s.
* ``static``: the same gyros on a static array (Earth rate only, the paper's setting).

Every run lasts 4 s after the fault starts.

Sizes. The physical limit for a bias on sensor j,
b_min,j = (z_{a/2} + z_b) sigma / sqrt(k (1 - A_jj)), with the engine's k = 50, a = 1e-8 / 2
(the engine gives half of its false-alarm probability to the window test and half to the
snapshot test) and detection probability 1 - b = 0.9; the k = 1 limit b1_j is the same for
a single epoch (the snapshot test). Multiples 1, 1.5, 3, 10, 100 and 1000 of:

* bias: b_min,j (rad/s);
* ramp: b_min,j per second (rad/s^2): the drift crosses the multiple of the MDF 1 s after
  it starts;
* scale: b_min,j / rms(h_j . w) over the faulty part of the run (dimensionless): the
  reading error delta_s h_j . w then has the multiple of the MDF as its rms (on the static
  array the Earth rate makes it exactly a bias of that size);
* noise: b1_j (extra white noise of that std: one faulty epoch is typically the size the
  snapshot test catches);
* intermittent: spikes of b1_j on 10 % of the epochs.

Isolation has a limit of its own: every test but the faulty sensor's must reject (with six
or more gyros the pairs' too), and the hardest, 'without S', sees only the share
s_j = min_S (1 - A^(-S)_jj) of the fault, so b_iso,j = (z_{a/2} + z_b) sigma / sqrt(k s_j):
1.90 x b_min on the dodecahedron (a pair nearly explains a single fault: sin 0.53), 1.70 x on
the cone (s_j = 0.138: the two neighbours of a cone sensor nearly explain its fault), 1.65 to
3.37 x on random7.

A configuration that tests fewer parity directions (``--set parity_dimensions=m``) is
judged by the limits of the directions it keeps (`limits.design_limits`): the shares are
what the m rows see of a fault, |V_m e_j|^2, and what the hardest 'without i' test within
them sees; a fault the kept directions cannot isolate (two sensors with one direction
between them: isolation share 0, limit inf) must be detected, never isolated wrongly, and
is left out of the sequences' parity steps (where no sensor of the remaining set can be
isolated at all, the step's sensor reads NaN instead). With every direction (the default)
these are the limits above, to the bit.

Double faults (arrays of six or more, whose redundancy mode isolates pairs): bias steps of
1.5, 3 and 10 x b_min,j on sensor j and, at the same time, on the next sensor in cyclic
order with 0.8 (``double``) or -0.6 (``double_opposed``) of that size. Detected at every
size; never a healthy sensor excluded; isolating both is not required (for some ratios
another pair explains the same parity vector, and the FDI then says 'ambiguous').

Sizeless faults: stuck-at (output frozen at its last healthy value), NaN readings, +inf
readings, the sensor missing from the message. Stuck-at on the static array is left out: a
constant input frozen is the input plus one frozen noise sample, a bias of about 1 sigma
below the MDF and no change of the mean at all; nothing in the readings tells it apart.

Disturbances that must not exclude anything: ``dropout`` (NaN for 50 ms, half of
missing_timeout), ``glitch`` (a burst of glitch_samples = 3 epochs of 10 and 1000 b1_j) and
``late`` (2 % of the messages delivered 1 to 400 epochs late, plus one duplicate: their
stamps go back, the engine rejects them; nothing else may change).

Sequences: on every geometry and condition, starting from each sensor in turn, bias faults
of 3 x the isolation limit of the remaining set, one after the other, isolated by parity
down to four sensors (the next sensor in cyclic order that the remaining set can isolate at
all, s_j >= 0.05: random7 without gyro_5 and gyro_6 cannot tell gyro_2 from gyro_7, whose
parity columns are 0.9996 parallel, so such a sensor is passed over and recorded), then one
sensor reads NaN (4 -> 3) and one goes missing from the message (3 -> 2):
both excluded after missing_timeout. Checked: each exclusion names the right sensor in its
time bound, the redundancy mode after each, the rate with three gyros (normalised error
squared against the reported covariance) and no rate with fewer than three.

A case passes when nothing is wrongly isolated, nothing is detected before the fault, every
fault at or above 1.5 x its MDF (and every sizeless one) is detected, and every fault at or
above 1.5 x its isolation limit (and every sizeless one) has its sensor isolated (all three
geometries isolate single faults: n >= 5). Rate NEES: mean of
e' P^-1 e over the epochs after the faulty sensor's exclusion (e = rate - truth, P the
reported covariance; about 3 when the covariance is right).

Field conditions (tools/field.py): still starts of 3 and 10 s, a minute of turning about one
axis before the others, the two real IMU recordings' motion, and 30 minutes of drifting
biases, on every geometry at the paper's and ten times the paper's misalignment: each a
healthy run that must raise nothing and the same run with a 20 sigma bias step (isolated
within 1 s) and a 5 sigma/s ramp (within 6 s). --quick runs the 30-minute drift on the
dodecahedron alone and one seed; the full campaign runs FIELD_SEEDS seeds.

Seeds: each case's sensor errors and noise come from ``SeedSequence`` of its parameters
(geometry, condition, sensor); the sizes and kinds of one sensor share that realisation
(common random numbers), so the engine runs to the fault start once per sensor and each
case continues from a copy of it. Cases run in parallel over --jobs processes.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from ..cli.common import ConfigError, check_writable, fail
from ..core.config import first_paragraph, plain_text
from ..io.threads import one_blas_thread
from . import field as field_conditions
from .campaign_plan import (
    AFTER,
    CONDITIONS,
    FIELD_SEEDS,
    KINDS,
    MULTIPLES,
    MUST_DETECT,
    RATE_HZ,
    SCHEMA_VERSION,
    plan,
    refusals,
)
from .campaign_report import (
    format_limits,
    format_sequences,
    format_summary,
    format_table,
    limits,
    passed,
    rows_of,
    summary_of,
)
from .campaign_run import run_sequence, run_task
from .limits import POWER
from .montecarlo import (
    GEOMETRIES,
    SEED,
    run_pool,
    scheduler_client,
)

PROG = "campaign"


# --------------------------------------------------------------------------------- main
def run_campaign(quick: bool = False, jobs: int = 2, progress: bool = True,
                 detector: str = "mvt", scheduler: Any = None) -> dict[str, Any]:
    """Run the plan over `jobs` processes, or on the Dask cluster of `scheduler` (an address
    or a ``distributed.Client``), with the engine's `detector`; returns the JSON document
    (its cases the same either way)."""
    refused = refusals(detector, quick)
    tasks, seq_tasks = plan(quick, detector)
    tasks = [t for t in tasks if f"{t.geometry}, {t.condition}" not in refused]
    seq_tasks = [t for t in seq_tasks if f"{t.geometry}, {t.condition}" not in refused]
    field_tasks = [(*ft, seed, detector) for seed in ((0,) if quick else FIELD_SEEDS)
                   for ft in field_conditions.field_tasks(quick)
                   if f"field: {', '.join(ft)}" not in refused]
    # the longest tasks first (the 30-minute drift, then the compensated ones), so that the
    # pool ends evenly
    field_tasks.sort(key=lambda ft: ft[2] != "drift30")
    tasks.sort(key=lambda t: (t.condition != "errors", t.geometry, t.sensor))
    work: list[tuple[str, Any]] = [*(("field", ft) for ft in field_tasks),
                                   *(("case", t) for t in tasks),
                                   *(("seq", s) for s in seq_tasks)]
    t0 = time.perf_counter()
    results = run_pool(_work, work, jobs, desc=PROG, unit="case", progress=progress,
                       weights=[len(x.cases) if w == "case" else 1 for w, x in work],
                       scheduler=scheduler)
    cases: list[dict[str, Any]] = []
    seqs: list[dict[str, Any]] = []
    fields: list[dict[str, Any]] = []
    for (what, _), res in zip(work, results, strict=True):
        if what == "field":
            fields += res
        elif what == "case":
            cases += res
        else:
            seqs.append(res)
    kind_order = {k: i for i, k in enumerate(KINDS)}
    cases.sort(key=lambda c: (c["condition"], c["geometry"], c["sensor"],
                              kind_order[c["kind"]], c["multiple"] or 0.0))
    seqs.sort(key=lambda s: (s["condition"], s["geometry"], s["order"]))
    forder = {k: i for i, k in enumerate(field_conditions.MOTIONS)}
    gorder = {k: i for i, k in enumerate(GEOMETRIES)}
    fields.sort(key=lambda f: (gorder[f["geometry"]], f["errors"], forder[f["motion"]],
                               f["seed"], f["case"] != "healthy", f["case"]))
    seconds = time.perf_counter() - t0
    return {
        "schema": SCHEMA_VERSION, "quick": quick, "jobs": jobs, "seconds": seconds,
        "scheduler": None if scheduler is None else str(getattr(
            scheduler, "scheduler_address", None) or scheduler),
        "settings": {"rate_hz": RATE_HZ, "after_fault_s": AFTER, "multiples": list(MULTIPLES),
                     "must_detect_multiple": MUST_DETECT, "detection_power": POWER,
                     "seed": SEED, "detector": detector,
                     "conditions": {k: c.describe() for k, c in CONDITIONS.items()},
                     "field_motions": {k: m.description
                                       for k, m in field_conditions.MOTIONS.items()},
                     "field_errors": field_conditions.ERROR_LEVELS,
                     "field_noise": field_conditions.NOISE,
                     "field_seeds": [0] if quick else list(FIELD_SEEDS)},
        "limits": limits(),
        "cases": cases, "rows": rows_of(cases), "sequences": seqs, "field": fields,
        "refused": refused, "summary": {**summary_of(cases, seqs, fields),
                                        "refused": len(refused)},
    }


def _work(item: tuple[str, Any]) -> Any:
    """One item of the campaign's work (in a worker process): a field task, a task's cases
    or a sequence."""
    what, task = item
    if what == "field":
        return _field_task(task)
    return run_task(task) if what == "case" else run_sequence(task)


def _field_task(ft: tuple[str, str, str, int, str]) -> list[dict[str, Any]]:
    gname, errors, mname, seed, detector = ft
    cases = field_conditions.run_field_task(gname, errors, mname, seed=seed, detector=detector)
    return [{**c, "seed": seed} for c in cases]


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=plain_text("\n".join(__doc__.splitlines()[2:])))
    ap.add_argument("--quick", action="store_true",
                    help="a subset: sizes 1.5x and 1000x only, one sequence per geometry "
                    "and condition")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on the Dask distributed cluster of this scheduler (for example "
                    "tcp://10.0.0.5:8786) instead of --jobs local processes")
    ap.add_argument("--detector", choices=("mvt", "glt", "glr"), default="mvt",
                    help="the engine's detector (mvt)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="an FDI parameter for every case (repeatable), e.g. "
                         "parity_widening=per_direction or parity_dimensions=2")
    ap.add_argument("--json", type=Path, help="also write every case and row as JSON here")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs must be at least 1")
    detector = ";".join([args.detector, *args.set])
    # a typo must not cost a whole campaign: refused everywhere, it is not run at all
    refused = refusals(detector, args.quick)
    if len(refused) == len(CONDITIONS) * len(GEOMETRIES) + len(
            field_conditions.field_tasks(args.quick)):
        ap.error(f"--set: {next(iter(refused.values()))}")
    if args.json:
        try:  # before the computation: a long run must not end in a traceback
            check_writable(args.json, "--json")
        except ConfigError as exc:
            fail(PROG, str(exc))
    args_given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "-m", f"skewed_imu_fdi.tools.{PROG}", *args_given])
    with scheduler_client(PROG, args.scheduler) as client:
        doc = run_campaign(args.quick, args.jobs, not args.no_progress, detector,
                           scheduler=client)
    doc["command"] = command
    print(f"command: {command}")
    for name, desc in doc["settings"]["conditions"].items():
        print(f"{name}: {desc}")
    print(format_limits(doc["limits"]))
    print()
    print(format_table(doc["rows"]))
    print()
    print(format_sequences(doc["sequences"]))
    print()
    print("Field conditions (tools/field.py), noise 1e-4 rad/s, 200 Hz:")
    print(field_conditions.format_field(doc["field"]))
    print()
    for where, why in doc["refused"].items():
        print(f"not run, the engine refuses this configuration there: {where}: {why}")
    print(format_summary(doc["summary"], doc["seconds"]))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0 if passed(doc["summary"]) else 1


if __name__ == "__main__":
    sys.exit(main())
