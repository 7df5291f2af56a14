"""bench_ab: the engine's speed at this tree against another commit, measured alternately.

A shared machine's speed drifts by ±20 % within minutes, so one run of `bench` per commit
says little about a few per cent. This checks the other commit out in a temporary git
worktree and times `FdiEngine.step_array` over `bench`'s scenarios in a fresh process per
run, alternating the two trees, CPU time, the best of `--repeat` passes per run; it prints
every run, then the best and the median of each case. A case is the array size, the
compensation (on or off) and the detector: by default n = 6 with MVT, without and with
compensation; or ``n:filter``, the compensation filter alone (predict, linearise and update
at every epoch, all sensors active: filter steps per second).

    python -m skewed_imu_fdi.tools.bench_ab --base 938561d
    python -m skewed_imu_fdi.tools.bench_ab --base 007e681 --cases 6:on:mvt,6:on:glr,16:on:mvt
    python -m skewed_imu_fdi.tools.bench_ab --base 007e681 --cases 6:filter,16:filter
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from ..core.config import first_paragraph

REPO = Path(__file__).resolve().parents[2]

#: timed in a child process with PYTHONPATH set to the tree; older trees had bench in cli/
CHILD = r"""
import gc, json, sys, time
import skewed_imu_fdi
try:
    from skewed_imu_fdi.tools import bench
except ImportError:
    from skewed_imu_fdi.cli import bench
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
epochs, repeat, cases = int(sys.argv[1]), int(sys.argv[2]), json.loads(sys.argv[3])
out = {}


def filter_alone(n, readings, stamps):
    from skewed_imu_fdi.core.compensation import CompensationFilter
    p = bench.shared_parameters(n, True)
    active = tuple(range(n))
    best = float("inf")
    for _ in range(repeat):
        f = CompensationFilter(bench.geometry(n)[1], noise_stddev=p["noise_stddev"],
                               misalignment_stddev=p["misalignment_stddev"],
                               scale_factor_stddev=p["scale_factor_stddev"],
                               bias_stddev=p["bias_stddev"], rate_process_noise=1.0)
        gc.collect()
        gc.disable()
        t0 = time.process_time()
        for k, stamp in enumerate(stamps):
            f.predict(stamp)
            f.update(f.linearise(readings[k], active), freeze_errors=False, excluded=())
        best = min(best, time.process_time() - t0)
        gc.enable()
    return len(stamps) / best


for n, mode, detector in cases:
    scen = bench.scenario(n, epochs, mode != "off")
    sim = scen.run()
    stamps = scen.stamps_ns(sim.t).tolist()
    if mode == "filter":
        out[f"{n}:filter"] = filter_alone(n, sim.readings, stamps)
        continue
    readings = sim.readings
    config = FdiConfig.from_parameters({**bench.shared_parameters(n, mode == "on"),
                                        "detector": detector})
    best = float("inf")
    for _ in range(repeat):
        engine = FdiEngine(config)
        gc.collect()
        gc.disable()
        t0 = time.process_time()
        for k, stamp in enumerate(stamps):
            engine.step_array(stamp, readings[k])
        best = min(best, time.process_time() - t0)
        gc.enable()
    out[f"{n}:{mode}:{detector}"] = len(stamps) / best
print(json.dumps({"package": skewed_imu_fdi.__file__, "cases": out}))
"""

#: n = 6, MVT, without and with compensation
DEFAULT_CASES = "6:off:mvt,6:on:mvt"


def parse_cases(text: str) -> list[tuple[int, str, str]]:
    """'n:on|off:detector' or 'n:filter', comma-separated, as (n, mode, detector) triples."""
    out = []
    for item in text.split(","):
        parts = item.strip().split(":")
        if len(parts) == 2 and parts[1] == "filter":
            parts.append("mvt")
        if len(parts) != 3 or not parts[0].isdigit() or int(parts[0]) < 4 or \
                parts[1] not in ("on", "off", "filter") or \
                parts[2] not in ("mvt", "glt", "glr"):
            raise ValueError(f"{item!r}: a case is n:on|off:mvt|glt|glr or n:filter with n "
                             "at least 4")
        out.append((int(parts[0]), parts[1], parts[2]))
    return out


def label(case: str) -> str:
    n, mode, *detector = case.split(":")
    if mode == "filter":
        return f"n = {n} compensation filter alone (steps/s)"
    return f"n = {n} {detector[0].upper()} {'with' if mode == 'on' else 'without'} compensation"


def time_tree(tree: Path, epochs: int, repeat: int,
              cases: list[tuple[int, str, str]]) -> dict[str, float]:
    """Epochs (filter steps for 'n:filter') per second in `tree` for each case, in a
    fresh process that imports the package from `tree` (run in it: `python -c` puts its
    working directory before PYTHONPATH)."""
    # one BLAS thread in both trees, whichever of them limits it itself
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", CHILD, str(epochs), str(repeat),
                           json.dumps(cases)], env=env, check=True, capture_output=True,
                          text=True, cwd=tree)
    got = json.loads(done.stdout.strip().splitlines()[-1])
    package = Path(got["package"]).resolve()
    if not package.is_relative_to(tree.resolve()):
        raise RuntimeError(f"the child timed {package}, not the tree {tree}")
    return got["cases"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_ab", description=first_paragraph(__doc__))
    ap.add_argument("--base", required=True, help="the commit to compare with (any git rev)")
    ap.add_argument("--runs", type=int, default=4, help="alternating runs per tree (4)")
    ap.add_argument("--repeat", type=int, default=7, help="passes per run, best kept (7)")
    ap.add_argument("--epochs", type=int, default=20000, help="epochs per scenario (20000)")
    ap.add_argument("--cases", default=DEFAULT_CASES,
                    help="comma-separated n:on|off:detector (on or off the compensation) "
                         f"or n:filter (the filter alone) (default {DEFAULT_CASES})")
    args = ap.parse_args(argv)
    try:
        cases = parse_cases(args.cases)
    except ValueError as exc:
        ap.error(f"--cases: {exc}")
    if min(args.runs, args.repeat, args.epochs) < 1:
        ap.error("--runs, --repeat and --epochs must be at least 1")
    rows: dict[str, list[dict[str, float]]] = {"base": [], "this": []}
    with tempfile.TemporaryDirectory(prefix="bench_ab_") as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-f",
                        str(base), args.base], check=True, capture_output=True)
        try:
            for i in range(args.runs):
                for name, tree in (("base", base), ("this", REPO)):
                    got = time_tree(tree, args.epochs, args.repeat, cases)
                    rows[name].append(got)
                    print(f"run {i + 1} {name:4}: " + ", ".join(
                        f"{k} {v:,.0f}" for k, v in got.items()) + " epochs/s", flush=True)
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force",
                            str(base)], check=False, capture_output=True)
    for key in rows["this"][0]:
        b = [r[key] for r in rows["base"]]
        t = [r[key] for r in rows["this"]]
        print(f"{label(key)}: best {max(t):,.0f} against {max(b):,.0f} "
              f"({100 * (max(t) / max(b) - 1):+.1f} %), median {statistics.median(t):,.0f} "
              f"against {statistics.median(b):,.0f} "
              f"({100 * (statistics.median(t) / statistics.median(b) - 1):+.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
