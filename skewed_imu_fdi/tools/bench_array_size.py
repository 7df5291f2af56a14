"""bench_array_size: what each array size costs the FDI engine, up to the largest it accepts.

    python -m skewed_imu_fdi.tools.bench_array_size [--sizes 6 8 12 16 24 32]
        [--faults 1 2 3] [--epochs 2000]

For every (n, max_simultaneous_faults) within `sensitivity.MAX_SENSORS`, in a process of its
own (one BLAS thread): a seeded random skewed array of n unit axes, the engine built from
its parameters (the hypothesis bank's build time), `epochs` healthy epochs at 200 Hz one at
a time (`step_array`, as fdi_node runs) and in blocks (`step_block`, as replay runs), and the
process's peak resident memory after both. Prints one row per case. A benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from math import comb

import numpy as np

from ..core.config import first_paragraph
from ..core.sensitivity import MAX_SENSORS

PROG = "bench_array_size"
T0 = 1_700_000_000 * 10**9
STEP = 5_000_000  # 200 Hz
SIGMA = 1e-5


def one(n: int, faults: int, epochs: int) -> dict[str, float]:
    """One case, in this process: build, per-epoch and block throughput, peak memory."""
    from ..core.engine import FdiConfig, FdiEngine

    rng = np.random.default_rng(n * 10 + faults)
    H = rng.normal(size=(n, 3))
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    params = {"sensor_ids": [f"g{i}" for i in range(n)], "sensor_axes": H.ravel().tolist(),
              "noise_stddev": SIGMA, "max_simultaneous_faults": faults}
    t = time.perf_counter()
    engine = FdiEngine(FdiConfig.from_parameters(params))
    build = time.perf_counter() - t
    M = rng.normal(scale=SIGMA, size=(epochs, n))
    stamps = T0 + np.arange(epochs, dtype=np.int64) * STEP
    t = time.perf_counter()
    for j in range(epochs):
        engine.step_array(int(stamps[j]), M[j])
    per_epoch = epochs / (time.perf_counter() - t)
    engine = FdiEngine(FdiConfig.from_parameters(params))
    t = time.perf_counter()
    engine.step_block(stamps, M, statistics=False)
    block = epochs / (time.perf_counter() - t)
    hyps = sum(comb(n, s) for s in range(faults + 1) if n - s >= 3)
    return {"n": n, "faults": faults, "hypotheses": hyps, "build_s": build,
            "epochs_per_s": per_epoch, "block_epochs_per_s": block,
            "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 8, 12, 16, 24, 32, 48, 64])
    ap.add_argument("--faults", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--epochs", type=int, default=2000)
    ap.add_argument("--one", type=int, nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(one(args.one[0], args.one[1], args.epochs)))
        return 0
    print(f"# {PROG}: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}")
    print("| n | max faults | hypotheses | build s | epochs/s (per epoch) | epochs/s (blocks) "
          "| peak MiB |")
    print("|---|---|---|---|---|---|---|")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    for faults in args.faults:
        for n in args.sizes:
            if n > MAX_SENSORS.get(faults, 0) or n - faults < 3:
                continue
            out = subprocess.run(
                [sys.executable, "-m", "skewed_imu_fdi.tools.bench_array_size", "--one",
                 str(n), str(faults), "--epochs", str(args.epochs)],
                env=env, capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"| {n} | {faults} | {r['hypotheses']} | {r['build_s']:.2f} "
                  f"| {r['epochs_per_s']:.0f} | {r['block_epochs_per_s']:.0f} "
                  f"| {r['peak_mib']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
