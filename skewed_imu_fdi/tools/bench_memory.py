"""bench_memory: replay's peak resident memory against the bag's length (issue 11).

    bench_memory [--epochs 100000 10000000] [--unsorted-epochs 100000 1000000]
                 [--dir DIR] [--keep]

Writes seeded healthy bags of the six-gyro dodecahedron at 1 kHz (the rates topic only,
the paper's noise, the array turning at 0.1 rad/s; written with raw CDR, which is much
faster than `simulate` for ten million epochs), then runs `replay BAG --params-file
config/dodecahedron6.yaml` on each in its own process under ``/usr/bin/time -v`` and prints
the peak resident set size ("Maximum resident set size") and the epochs per second.
"unsorted" bags have one epoch in the middle stamped 10 s ahead, so that their stamps go
backwards once: replay then reads them a second time and sorts them in bounded memory
(spilled runs). Bags are cached in --dir (default: a temporary folder, removed unless
--keep). A benchmark, not a test.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from ..core.config import first_paragraph
from ..io.bags import JOINT_STATE_TYPE, RATES_TOPIC, TYPESTORE, BagWriter, joint_state

PROG = "bench_memory"
PARAMS = Path(__file__).resolve().parents[2] / "config" / "dodecahedron6.yaml"
T0 = 1_700_000_000 * 10**9
STEP = 1_000_000  # 1 kHz
BLOCK = 100_000
SEED = 11


def _params_file() -> Path:
    if PARAMS.is_file():
        return PARAMS
    from ament_index_python.packages import get_package_share_directory  # installed

    return Path(get_package_share_directory("skewed_imu_fdi")) / "config" / "dodecahedron6.yaml"


def write_bag(path: Path, epochs: int, unsorted: bool) -> None:
    """A healthy six-gyro bag of `epochs` epochs (one stamped 10 s ahead if `unsorted`)."""
    params = yaml.safe_load(_params_file().read_text())["/**"]["ros__parameters"]
    ids = list(params["sensor_ids"])
    axes = np.reshape(params["sensor_axes"], (-1, 3))
    sigma = float(params["noise_stddev"])
    # The CDR of a JointState with these names: everything but stamp and velocities fixed.
    probe = bytes(TYPESTORE.serialize_cdr(
        joint_state(T0, "imu_array", ids, np.arange(1.0, len(ids) + 1.0)), JOINT_STATE_TYPE))
    at = probe.index(np.float64(1.0).tobytes())
    head, tail = bytearray(probe[:at]), probe[at + 8 * len(ids):]
    rng = np.random.default_rng(SEED)
    jump = epochs // 2 if unsorted else -1
    with BagWriter(path) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        for start in range(0, epochs, BLOCK):
            k = min(BLOCK, epochs - start)
            readings = axes @ np.array([0.1, 0.0, 0.0]) + rng.normal(0.0, sigma, (k, len(ids)))
            for j in range(k):
                i = start + j
                ns = T0 + i * STEP + (10 * 10**9 if i == jump else 0)
                head[4:12] = divmod(ns, 10**9)[0].to_bytes(4, "little") + \
                    divmod(ns, 10**9)[1].to_bytes(4, "little")
                bag.write_raw(RATES_TOPIC, T0 + i * STEP,
                              bytes(head) + readings[j].tobytes() + tail)


def measure(bag: Path) -> tuple[float, float, str]:
    """(peak RSS in MB, seconds, first line of the summary) of one replay process."""
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "skewed_imu_fdi.cli.replay", str(bag),
           "--params-file", str(_params_file())]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{PROG}: replay failed: {proc.stderr.strip().splitlines()[-1]}")
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)
    assert rss is not None, proc.stderr
    return int(rss.group(1)) / 1024.0, seconds, proc.stdout.splitlines()[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--epochs", type=int, nargs="+", default=[100_000, 10_000_000],
                    help="lengths of the bags whose stamps are in order")
    ap.add_argument("--unsorted-epochs", type=int, nargs="*", default=[100_000, 1_000_000],
                    help="lengths of the bags whose stamps go backwards once")
    ap.add_argument("--dir", type=Path, help="cache the bags here (default: a temporary "
                    "folder, removed at the end)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args(argv)
    if not Path("/usr/bin/time").is_file():
        ap.error("needs /usr/bin/time (GNU time) for the peak resident set size")
    folder = args.dir or Path(tempfile.mkdtemp(prefix="bench_memory-"))
    folder.mkdir(parents=True, exist_ok=True)
    print(f"{PROG}: Python {platform.python_version()}, {platform.machine()}, bags in {folder}")
    print("| bag | epochs | bag size | peak RSS | replay time | epochs/s |")
    print("| --- | --- | --- | --- | --- | --- |")
    try:
        for unsorted, sizes in ((False, args.epochs), (True, args.unsorted_epochs)):
            for n in sizes:
                bag = folder / f"{'unsorted' if unsorted else 'sorted'}_{n}"
                if not (bag / "metadata.yaml").is_file():
                    shutil.rmtree(bag, ignore_errors=True)
                    write_bag(bag, n, unsorted)
                size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
                rss, seconds, summary = measure(bag)
                assert summary.startswith(f"{n} epochs"), summary
                kind = "stamps go back once" if unsorted else "stamps in order"
                print(f"| {kind} | {n:,} | {size:,.0f} MB | {rss:,.0f} MB | {seconds:,.1f} s "
                      f"| {n / seconds:,.0f} |", flush=True)
    finally:
        if args.dir is None and not args.keep:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
