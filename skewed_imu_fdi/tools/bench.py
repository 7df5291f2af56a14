"""bench: replay throughput in epochs per second, for n = 6 and n = 12, on one core.

    bench [--epochs N] [--repeat R] [--sizes 6,12] [--compensation off,on]
          [--detectors mvt[,glt,glr]] [--json FILE]
          [--scale [--scale-sizes 4,6,8,12,16] [--scale-epochs N]]

For each array size a seeded healthy scenario (n = 6: the dodecahedron; n = 12: random unit
axes) is written with `simulate`'s bag writer into a temporary folder: without sensor
errors (compensation off), or with tactical-grade gyros, misalignment 3.1e-3 rad, scale
factor 0.001 and biases of 3 sigma under rates of up to 2 rad/s (compensation on: the
section 4 filter runs). Then, best of R:

* engine: `FdiEngine.step_array` over the readings already in memory, epoch by epoch (as
  fdi_node runs it);
* in blocks: `FdiEngine.step_block` over the same, BLOCK epochs per call, without per-epoch
  statistics (as replay without an output bag runs it);
* replay --per-epoch: `replay()` end to end without an output bag (bag reading, name
  mapping, the engine epoch by epoch);
* replay: the same in blocks (replay's default);
* replay --output: in blocks, also writing `/diagnostics` and `fdi/imu` to a new bag;
* rosbags: the `rosbags` library alone reading the same bag and deserializing every message
  of the rates topic (its rosbag2 `Reader` and the Jazzy type store's `deserialize_cdr`),
  the rate replay is measured against (issue 14).

Each figure is for every `--detectors` entry (the `detector` parameter; default mvt), so
that glr's cost is measured beside mvt's in the same run. With --scale, a second table
follows: the engine alone (`FdiEngine.step_array`, readings in
memory, the same seeded scenarios) for n = 4, 6, 8, 12 and 16 (n = 6 the dodecahedron, the
others random unit axes), without and with compensation, beside the number of isolation
hypotheses (``len(engine.bank.hypotheses)``: detection, every single and every pair
exclusion that leaves a parity relation) and of stacked parity rows (``engine.bank.n_rows``)
that every epoch projects; "real time" marks at least 1000 epochs/s (a 1 kHz array).

The process is first pinned to one core (CPU 0, or the lowest one it may use). This is a
benchmark, not a test.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import shlex
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader

from ..cli.replay import replay
from ..cli.simulate import write_scenario_bag
from ..core.config import first_paragraph
from ..core.engine import FdiConfig, FdiEngine
from ..core.geometry import dodecahedron6
from ..io.bags import TYPESTORE
from ..io.threads import one_blas_thread
from ..sim.scenario import Scenario
from ..topics import RATES_TOPIC

PROG = "bench"
RATE_HZ = 1000.0
NOISE = 6.871368e-08  # the paper's noise, rad/s
SEED = 7
BLOCK = 4096  # epochs per FdiEngine.step_block call of the engine-in-blocks figure


def geometry(n: int, seed: int = SEED) -> tuple[list[str], np.ndarray]:
    """n = 6: the dodecahedron; otherwise n seeded random unit axes."""
    if n == 6:
        return dodecahedron6()
    rng = np.random.default_rng([seed, n])
    H = rng.normal(size=(n, 3))
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    return [f"gyro_{i + 1}" for i in range(n)], H


#: sensor errors of the compensated runs (the maneuvering scenarios of config/scenarios/)
ERRORS = {"noise_stddev": 1e-5, "misalignment_stddev": 3.1416e-3, "scale_factor_stddev": 1e-3,
          "bias_stddev": 3e-5}


def shared_parameters(n: int, compensation: bool = False) -> dict[str, Any]:
    """The contract's shared parameters for an n-gyro array (FDI settings: defaults)."""
    ids, H = geometry(n)
    out = {"sensor_ids": ids, "sensor_axes": [float(x) for x in H.ravel()],
           "noise_stddev": NOISE}
    return {**out, **ERRORS} if compensation else out


def scenario(n: int, epochs: int, compensation: bool = False) -> Scenario:
    """A healthy, seeded run of ``epochs`` samples at 1 kHz with a sinusoidal maneuver."""
    params = {
        **shared_parameters(n, compensation),
        "rate_hz": RATE_HZ,
        "duration": epochs / RATE_HZ,
        "seed": SEED,
        "motion": "sinusoid",
        "motion_amplitude": [2.0, 1.0, 0.5] if compensation else [0.5, 0.3, 0.2],
        "motion_frequency": [0.4, 0.3, 0.2],
    }
    return Scenario.from_parameters(params)[0]


def best_of(repeat: int, fn: Callable[[], object]) -> float:
    """Shortest wall time of ``repeat`` calls, in seconds (garbage collector off while timed)."""
    best = float("inf")
    for _ in range(repeat):
        gc.collect()
        gc.disable()
        try:
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
        finally:
            gc.enable()
    return best


def rosbags_deserialize(bag: Path) -> int:
    """Read every message of the rates topic of `bag` (what replay reads) and deserialize it
    with rosbags alone; the count."""
    count = 0
    with Reader(bag) as reader:
        rates = [c for c in reader.connections if c.topic == RATES_TOPIC]
        for conn, _t, raw in reader.messages(connections=rates):
            TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            count += 1
    return count


def measure(n: int, epochs: int, repeat: int, work: Path,
            compensation: bool = False, detector: str = "mvt",
            rosbags_seconds: float | None = None) -> dict[str, Any]:
    """Epochs per second of the three stages for one array size and detector, and of rosbags
    on the same bag (`rosbags_seconds`: already measured for it, with another detector)."""
    scen = scenario(n, epochs, compensation)
    tag = f"n{n}{'-comp' if compensation else ''}"
    bag = work / tag
    if not bag.exists():
        write_scenario_bag(scen, bag)
    sim = scen.run()
    readings = sim.readings
    stamps = scen.stamps_ns(sim.t).tolist()
    count = len(stamps)
    config = FdiConfig.from_parameters({**shared_parameters(n, compensation),
                                        "detector": detector})
    assert config.compensation_enabled == compensation

    def engine_only() -> None:
        engine = FdiEngine(config)
        for k, stamp in enumerate(stamps):
            engine.step_array(stamp, readings[k])

    stamp_array = np.array(stamps, dtype=np.int64)

    def engine_blocks() -> None:
        engine = FdiEngine(config)
        for i in range(0, count, BLOCK):
            engine.step_block(stamp_array[i : i + BLOCK], readings[i : i + BLOCK],
                              statistics=False)

    out = work / f"{tag}-out"
    seconds = {
        "engine": best_of(repeat, engine_only),
        "engine_blocks": best_of(repeat, engine_blocks),
        "replay_per_epoch": best_of(repeat, lambda: replay(bag, config, per_epoch=True)),
        "replay": best_of(repeat, lambda: replay(bag, config)),
        "replay_output": best_of(repeat, lambda: replay(bag, config, output=out, overwrite=True)),
        "rosbags": best_of(repeat, lambda: rosbags_deserialize(bag))
        if rosbags_seconds is None else rosbags_seconds,
    }
    return {"n": n, "compensation": compensation, "detector": detector, "epochs": count,
            "seconds": seconds, "epochs_per_s": {k: count / v for k, v in seconds.items()}}


def measure_engine(n: int, epochs: int, repeat: int, compensation: bool) -> dict[str, Any]:
    """Epochs per second of the engine alone, and the size of its hypothesis bank."""
    scen = scenario(n, epochs, compensation)
    sim = scen.run()
    readings = sim.readings
    stamps = scen.stamps_ns(sim.t).tolist()
    config = FdiConfig.from_parameters(shared_parameters(n, compensation))
    assert config.compensation_enabled == compensation
    bank = FdiEngine(config).bank

    def engine_only() -> None:
        engine = FdiEngine(config)
        for k, stamp in enumerate(stamps):
            engine.step_array(stamp, readings[k])

    seconds = best_of(repeat, engine_only)
    return {"n": n, "compensation": compensation, "epochs": len(stamps),
            "hypotheses": len(bank.hypotheses), "parity_rows": int(bank.n_rows),
            "seconds": seconds, "epochs_per_s": len(stamps) / seconds,
            "real_time_1khz": len(stamps) / seconds >= RATE_HZ}


def format_scale_table(rows: list[dict[str, Any]]) -> str:
    by = {(r["n"], r["compensation"]): r for r in rows}
    sizes = sorted({r["n"] for r in rows})
    head = (f"{'n':>3} {'hypotheses':>10} {'parity rows':>11} {'engine, comp. off':>18} "
            f"{'engine, comp. on':>17}")
    lines = [head, "-" * len(head)]
    for n in sizes:
        any_row = by.get((n, False)) or by[(n, True)]
        cells = []
        for comp in (False, True):
            r = by.get((n, comp))
            cells.append("-" if r is None else
                         f"{r['epochs_per_s']:,.0f}{'' if r['real_time_1khz'] else ' (!)'}")
        lines.append(f"{n:>3} {any_row['hypotheses']:>10} {any_row['parity_rows']:>11} "
                     f"{cells[0]:>18} {cells[1]:>17}")
    lines.append(f"(epochs per second of FdiEngine.step_array alone, best of the repeats, one "
                 f"core; (!) below {RATE_HZ:,.0f}/s: not real time at 1 kHz)")
    return "\n".join(lines)


def machine() -> dict[str, Any]:
    """CPU model, Python version and the cores this process may run on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "python": platform.python_version(), "platform": platform.platform(),
            "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
            else None}


def format_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'n':>3} {'compensation':>12} {'detector':>8} {'epochs':>7} {'engine':>10} "
            f"{'in blocks':>10} {'replay --per-epoch':>18} {'replay':>10} "
            f"{'replay --output':>15} {'rosbags':>10}")
    lines = [head, "-" * len(head)]
    for r in rows:
        e = r["epochs_per_s"]
        comp = "on" if r.get("compensation") else "off"
        lines.append(f"{r['n']:>3} {comp:>12} {r.get('detector', 'mvt'):>8} {r['epochs']:>7} "
                     f"{e['engine']:>10,.0f} {e['engine_blocks']:>10,.0f} "
                     f"{e['replay_per_epoch']:>18,.0f} {e['replay']:>10,.0f} "
                     f"{e['replay_output']:>15,.0f} {e['rosbags']:>10,.0f}")
    lines.append("(epochs per second, best of the repeats, one core; engine: step_array epoch "
                 "by epoch (fdi_node's way), in blocks: step_block; replay in blocks unless "
                 "--per-epoch; rosbags: its reader and deserializer alone on the same bag, "
                 "messages per second)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--epochs", type=int, default=20000, help="epochs per scenario (20000)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per figure, best kept (3)")
    ap.add_argument("--sizes", default="6,12", help="array sizes, comma separated (6,12)")
    ap.add_argument("--compensation", default="off,on",
                    help="without and/or with sensor errors and the compensation filter (off,on)")
    ap.add_argument("--detectors", default="mvt",
                    help="detectors to measure, comma separated: mvt, glt, glr (mvt)")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON here")
    ap.add_argument("--scale", action="store_true",
                    help="also the scale table: the engine alone for --scale-sizes, "
                    "hypotheses and parity rows")
    ap.add_argument("--scale-sizes", default="4,6,8,12,16",
                    help="array sizes of the scale table (4,6,8,12,16)")
    ap.add_argument("--scale-epochs", type=int,
                    help="epochs per scale scenario (default: --epochs)")
    args = ap.parse_args(argv)
    try:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--sizes: not a list of integers: {args.sizes!r}")
    modes = [m.strip() for m in args.compensation.split(",") if m.strip()]
    if not modes or any(m not in ("off", "on") for m in modes):
        ap.error(f"--compensation: a list of off and on, got {args.compensation!r}")
    detectors = [d.strip() for d in args.detectors.split(",") if d.strip()]
    if not detectors or any(d not in ("mvt", "glt", "glr") for d in detectors):
        ap.error(f"--detectors: a list of mvt, glt and glr, got {args.detectors!r}")
    if args.epochs < 1 or args.repeat < 1 or not sizes or min(sizes) < 4:
        ap.error("--epochs and --repeat must be at least 1, sizes at least 4")
    try:
        scale_sizes = [int(s) for s in args.scale_sizes.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--scale-sizes: not a list of integers: {args.scale_sizes!r}")
    scale_epochs = args.epochs if args.scale_epochs is None else args.scale_epochs
    if args.scale and (not scale_sizes or min(scale_sizes) < 4 or scale_epochs < 1):
        ap.error("--scale-sizes at least 4, --scale-epochs at least 1")

    if hasattr(os, "sched_setaffinity"):
        allowed = os.sched_getaffinity(0)
        try:
            os.sched_setaffinity(0, {0} if 0 in allowed else {min(allowed)})
        except OSError as exc:
            print(f"{PROG}: warning: cannot pin to one core: {exc}", file=sys.stderr)
    info = machine()
    args_given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "-m", "skewed_imu_fdi.tools.bench", *args_given])
    print(f"command: {command}")
    print(f"machine: {info['cpu']}, Python {info['python']}, cores {info['affinity']}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="skewed_imu_fdi-bench-") as tmp:
        for mode in modes:
            for n in sizes:
                same_bag: float | None = None  # rosbags' time does not depend on the detector
                for det in detectors:
                    rows.append(measure(n, args.epochs, args.repeat, Path(tmp), mode == "on",
                                        det, same_bag))
                    same_bag = rows[-1]["seconds"]["rosbags"]
    print(format_table(rows))
    scale: list[dict[str, Any]] = []
    if args.scale:
        for comp in (False, True):
            for n in scale_sizes:
                scale.append(measure_engine(n, scale_epochs, args.repeat, comp))
        print()
        print(format_scale_table(scale))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc: dict[str, Any] = {"command": command, "machine": info, "epochs": args.epochs,
                               "repeat": args.repeat, "results": rows}
        if args.scale:
            doc["scale"] = scale
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
