"""bench_blas: the engine with OpenBLAS's default threads against one BLAS thread.

    python -m skewed_imu_fdi.tools.bench_blas [--sizes 6,16] [--epochs N] [--runs R]
                                              [--parallel P]

For each array size, `bench`'s seeded scenario with sensor errors (the compensation filter
on) is run through `FdiEngine.step_array` epoch by epoch, in a fresh process per run, on
every core this process may use: once with BLAS as numpy loads it (OpenBLAS starts one
thread per core) and once limited to one thread (`io.threads.one_blas_thread`, what the
nodes, replay and the Monte Carlo workers do), alternating, R runs each. Printed: wall
time and CPU time per run (best of R), epochs per second of wall time, and the ratio.
This is a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
from typing import Any

from ..core.config import first_paragraph
from .bench import machine

PROG = "bench_blas"
CHILD = """
import json, sys, time
mode, n, epochs = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
if mode == "one":
    from skewed_imu_fdi.io.threads import one_blas_thread
    one_blas_thread()
import threadpoolctl
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.tools.bench import scenario, shared_parameters
scen = scenario(n, epochs, True)
sim = scen.run()
stamps = scen.stamps_ns(sim.t).tolist()
config = FdiConfig.from_parameters(shared_parameters(n, True))
engine = FdiEngine(config)
engine.step_array(stamps[0], sim.readings[0])  # the first calls' costs out of the timing
wall, cpu = time.perf_counter(), time.process_time()
for k in range(1, len(stamps)):
    engine.step_array(stamps[k], sim.readings[k])
threads = [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
print(json.dumps({"wall": time.perf_counter() - wall, "cpu": time.process_time() - cpu,
                  "epochs": len(stamps) - 1, "threads": threads}))
"""


def run(mode: str, n: int, epochs: int, parallel: int = 1) -> dict[str, Any]:
    """`parallel` child processes at once; the figures of the slowest."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, mode, str(n), str(epochs)],
                              env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(parallel)]
    results = []
    for proc in procs:
        out, _ = proc.communicate()
        if proc.returncode:
            raise RuntimeError(f"{PROG}: a {mode} run of n = {n} failed")
        results.append(json.loads(out.strip().splitlines()[-1]))
    return max(results, key=lambda r: r["wall"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--sizes", default="6,16", help="array sizes, comma separated (6,16)")
    ap.add_argument("--epochs", type=int, default=2000, help="epochs per run (2000)")
    ap.add_argument("--runs", type=int, default=3, help="alternating runs per mode (3)")
    ap.add_argument("--parallel", type=int, default=1,
                    help="processes at once per run, as Monte Carlo workers (1)")
    args = ap.parse_args(argv)
    try:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--sizes: not a list of integers: {args.sizes!r}")
    if not sizes or min(sizes) < 4 or args.epochs < 2 or min(args.runs, args.parallel) < 1:
        ap.error("sizes at least 4, --epochs at least 2, --runs and --parallel at least 1")
    info = machine()
    given = sys.argv[1:] if argv is None else argv
    print(f"command: {shlex.join(['python', '-m', 'skewed_imu_fdi.tools.bench_blas', *given])}")
    print(f"machine: {info['cpu']}, Python {info['python']}, cores {info['affinity']}")
    print("| n | BLAS threads | wall s | CPU s | epochs/s (wall) |")
    print("|---|---|---|---|---|")
    for n in sizes:
        best: dict[str, dict[str, Any]] = {}
        for _ in range(args.runs):
            for mode in ("default", "one"):
                r = run(mode, n, args.epochs, args.parallel)
                if mode not in best or r["wall"] < best[mode]["wall"]:
                    best[mode] = r
        for mode in ("default", "one"):
            r = best[mode]
            print(f"| {n} | {','.join(map(str, r['threads']))} | {r['wall']:.2f} | "
                  f"{r['cpu']:.2f} | {r['epochs'] / r['wall']:,.0f} |")
        print(f"| {n} | wall time, default / one: "
              f"{best['default']['wall'] / best['one']['wall']:.2f} | | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
