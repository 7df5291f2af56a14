"""bench_replay: replay end to end on a half-hour bag against rosbags reading the same bag,
each a fresh process, side by side (issue 14's yardstick).

    bench_replay [--repeat R] [--duration S] [--rate HZ] [--json FILE]

Two seeded six-gyro bags of `--duration` seconds at `--rate` Hz (default 1800 s at 200 Hz:
360,000 epochs) are simulated into a temporary folder: without sensor errors (the
compensation off) and with the drift scenario's errors (`config/scenarios/
drift_dodecahedron6.yaml`: misalignment, scale factor, biases that walk; the filter on).
For each, best of R alternating runs, process start included:

* replay: ``python -m skewed_imu_fdi.cli.replay BAG --params-file PARAMS -q`` (in blocks);
* replay --per-epoch: the same, one epoch at a time as fdi_node;
* replay --output: in blocks, writing fdi/imu, /diagnostics and fdi/statistics (10 Hz);
* rosbags: a process that opens the bag with rosbags' rosbag2 Reader and deserializes every
  message of the rates topic with the Jazzy type store (what replay reads).

Epochs (messages) per second of each. This is a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from ..cli.simulate import load_scenario, write_scenario_bag
from ..core.config import first_paragraph
from ..io.threads import one_blas_thread
from .bench import machine

PROG = "bench_replay"
REPO = Path(__file__).resolve().parents[2]
DRIFT = REPO / "config" / "scenarios" / "drift_dodecahedron6.yaml"
#: the errors the compensation-off bag leaves out
ERRORS = ("misalignment_stddev", "scale_factor_stddev", "bias_stddev", "bias_random_walk")

ROSBAGS = """
import sys
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
store = get_typestore(Stores.ROS2_JAZZY)
n = 0
with Reader(sys.argv[1]) as r:
    conns = [c for c in r.connections if c.topic == sys.argv[2]]
    for conn, _t, raw in r.messages(connections=conns):
        store.deserialize_cdr(raw, conn.msgtype)
        n += 1
print(n)
"""


def parameter_files(work: Path, duration: float, rate: float) -> dict[str, Path]:
    """The drift scenario at this duration and rate, with its errors (on) and without (off),
    its fault left out (a healthy bag)."""
    doc = yaml.safe_load(DRIFT.read_text())
    out = {}
    for mode in ("off", "on"):
        params = dict(doc["/**"]["ros__parameters"])
        params.update(duration=duration, rate_hz=rate)
        for key in ("fault_sensors", "fault_kinds", "fault_starts", "fault_magnitudes"):
            params.pop(key, None)
        if mode == "off":
            for key in ERRORS:
                params[key] = 0.0
        path = out[mode] = work / f"{mode}.yaml"
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return out


def timed(cmd: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{shlex.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
    return seconds, proc.stdout


def measure(bag: Path, params: Path, epochs: int, repeat: int) -> dict[str, Any]:
    py = sys.executable
    cmds = {
        "replay": [py, "-m", "skewed_imu_fdi.cli.replay", str(bag), "--params-file",
                   str(params), "-q"],
        "replay_per_epoch": [py, "-m", "skewed_imu_fdi.cli.replay", str(bag),
                             "--params-file", str(params), "-q", "--per-epoch"],
        "replay_output": [py, "-m", "skewed_imu_fdi.cli.replay", str(bag), "--params-file",
                          str(params), "-q", "--output", str(bag.parent / f"{bag.name}-out"),
                          "--overwrite"],
        "rosbags": [py, "-c", ROSBAGS, str(bag), "/imu_array/rates"],
    }
    best = {k: float("inf") for k in cmds}
    for _ in range(repeat):  # alternating, so that the machine's moods hit all alike
        for key, cmd in cmds.items():
            seconds, out = timed(cmd)
            if key == "rosbags" and int(out.split()[-1]) != epochs:
                raise RuntimeError(f"rosbags read {out.strip()} messages, not {epochs}")
            best[key] = min(best[key], seconds)
    return {"epochs": epochs, "seconds": best,
            "epochs_per_s": {k: epochs / v for k, v in best.items()}}


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--repeat", type=int, default=3, help="alternating runs, best kept (3)")
    ap.add_argument("--duration", type=float, default=1800.0, help="seconds of bag (1800)")
    ap.add_argument("--rate", type=float, default=200.0, help="epochs per second (200)")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON here")
    args = ap.parse_args(argv)
    if args.repeat < 1 or args.duration <= 0 or args.rate <= 0:
        ap.error("--repeat at least 1, --duration and --rate positive")
    info = machine()
    given = sys.argv[1:] if argv is None else argv
    print(f"command: {shlex.join(['python', '-m', 'skewed_imu_fdi.tools.bench_replay', *given])}")
    print(f"machine: {info['cpu']}, Python {info['python']}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="skewed_imu_fdi-bench-replay-") as tmp:
        work = Path(tmp)
        for mode, params in parameter_files(work, args.duration, args.rate).items():
            scenario, _ = load_scenario(params)
            bag = work / f"bag-{mode}"
            epochs = write_scenario_bag(scenario, bag)
            row = {"compensation": mode, **measure(bag, params, epochs, args.repeat)}
            rows.append(row)
            e = row["epochs_per_s"]
            print(f"compensation {mode}: {epochs:,} epochs; replay {e['replay']:,.0f}/s, "
                  f"replay --per-epoch {e['replay_per_epoch']:,.0f}/s, replay --output "
                  f"{e['replay_output']:,.0f}/s, rosbags "
                  f"{e['rosbags']:,.0f} messages/s; replay / rosbags = "
                  f"{e['replay'] / e['rosbags']:.2f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"machine": info, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
