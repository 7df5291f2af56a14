"""bench_ab: the engine's speed at this tree against another commit, measured alternately.

A shared machine's speed drifts by ±20 % within minutes, so one run of `bench` per commit
says little about a few per cent. This checks the other commit out in a temporary git
worktree and times `FdiEngine.step_array` over `bench`'s scenarios (n = 6, without and with
compensation) in a fresh process per run, alternating the two trees, CPU time, the best
of `--repeat` passes per run; it prints every run, then the best and the median of each.

    python -m skewed_imu_fdi.tools.bench_ab --base 938561d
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
try:
    from skewed_imu_fdi.tools import bench
except ImportError:
    from skewed_imu_fdi.cli import bench
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
epochs, repeat = int(sys.argv[1]), int(sys.argv[2])
out = {}
for comp in (False, True):
    scen = bench.scenario(6, epochs, comp)
    sim = scen.run()
    stamps = scen.stamps_ns(sim.t).tolist()
    readings = sim.readings
    config = FdiConfig.from_parameters(bench.shared_parameters(6, comp))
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
    out["on" if comp else "off"] = len(stamps) / best
print(json.dumps(out))
"""


def time_tree(tree: Path, epochs: int, repeat: int) -> dict[str, float]:
    """Epochs per second of the engine in `tree`, without ("off") and with ("on")
    compensation, in a fresh process."""
    # one BLAS thread in both trees, whichever of them limits it itself
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", CHILD, str(epochs), str(repeat)], env=env,
                          check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_ab", description=first_paragraph(__doc__))
    ap.add_argument("--base", required=True, help="the commit to compare with (any git rev)")
    ap.add_argument("--runs", type=int, default=4, help="alternating runs per tree (4)")
    ap.add_argument("--repeat", type=int, default=7, help="passes per run, best kept (7)")
    ap.add_argument("--epochs", type=int, default=20000, help="epochs per scenario (20000)")
    args = ap.parse_args(argv)
    rows: dict[str, list[dict[str, float]]] = {"base": [], "this": []}
    with tempfile.TemporaryDirectory(prefix="bench_ab_") as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-f",
                        str(base), args.base], check=True, capture_output=True)
        try:
            for i in range(args.runs):
                for name, tree in (("base", base), ("this", REPO)):
                    got = time_tree(tree, args.epochs, args.repeat)
                    rows[name].append(got)
                    print(f"run {i + 1} {name:4}: without compensation {got['off']:9,.0f} "
                          f"epochs/s, with {got['on']:8,.0f}", flush=True)
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force",
                            str(base)], check=False, capture_output=True)
    for key, label in (("off", "without compensation"), ("on", "with compensation")):
        b = [r[key] for r in rows["base"]]
        t = [r[key] for r in rows["this"]]
        print(f"{label}: best {max(t):,.0f} against {max(b):,.0f} "
              f"({100 * (max(t) / max(b) - 1):+.1f} %), median {statistics.median(t):,.0f} "
              f"against {statistics.median(b):,.0f} "
              f"({100 * (statistics.median(t) / statistics.median(b) - 1):+.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
