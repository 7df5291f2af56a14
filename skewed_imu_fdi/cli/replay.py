"""replay: run a bag through the same FDI engine as fdi_node (CONTRACT.md, 'replay').

    replay INPUT_BAG --params-file PARAMS.yaml [--output OUT_BAG] [--events EVENTS.json]
           [--statistics off|diagnostics|every_epoch]

Exit status: 0 on success; 3 when INPUT_BAG is truncated mid-file: every epoch before the
break is processed and the outputs are written, flagged ("truncated": true and a "warning"
in the events JSON, a warning on stderr); 1 with a one-line error for an unreadable bag, a
missing topic or bad parameters (no output is written); 2 for bad command-line usage.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bagio import BagError, BagTruncated, BagWriter, read_rates
from ..core.config import ConfigError
from ..core.engine import FdiConfig, FdiEngine
from ..core.inputs import NameMapper
from ..fdi_outputs import (
    DIAGNOSTICS_TOPIC,
    IMU_TOPIC,
    STATISTICS_MODES,
    FdiOutputs,
    output_topics,
)
from ..nodes.specs import FDI_NODE_PARAMETER_NAMES, SIMULATOR_NODE_PARAMETER_NAMES
from ..scenario import SCENARIO_PARAMETERS
from .common import check_writable, fail, load_params

PROG = "replay"
EXIT_TRUNCATED = 3  # the input bag ended mid-file: results up to the break, flagged
#: fdi_node's and simulator_node's own parameters: not the engine's, ignored here.
NODE_PARAMETERS = tuple(dict.fromkeys(FDI_NODE_PARAMETER_NAMES + SIMULATOR_NODE_PARAMETER_NAMES))
__all__ = ["DIAGNOSTICS_TOPIC", "IMU_TOPIC", "NODE_PARAMETERS", "ReplayResult", "replay"]


@dataclass
class ReplayResult:
    summary: dict[str, Any]
    rates: list[tuple[int, np.ndarray]] = field(default_factory=list)


def fdi_config_from_file(path: str | Path, node_name: str = "fdi_node") -> FdiConfig:
    """The engine settings in a parameter file (the scenario's own parameters ignored)."""
    params = load_params(path, [node_name, "replay"])
    ignore = tuple(s.name for s in SCENARIO_PARAMETERS) + NODE_PARAMETERS
    return FdiConfig.from_parameters(params, ignore=ignore)


def load_epochs(
    path: Path, topic: str, warnings: list[str] | None = None
) -> list[tuple[int, list[str], np.ndarray]]:
    """All epochs of the rates topic, sorted by header stamp (stable for equal stamps).

    A bag truncated mid-file raises BagTruncated, unless `warnings` is given: then the
    epochs before the break are returned and the reason appended to it.
    """
    epochs: list[tuple[int, list[str], np.ndarray]] = []
    try:
        for m in read_rates(path, topic):
            epochs.append((m.stamp_ns, m.names, m.velocities))
    except BagTruncated as exc:
        if warnings is None:
            raise
        warnings.append(str(exc))
    epochs.sort(key=lambda e: e[0])
    return epochs


def check_epochs_match(epochs: list[tuple[int, list[str], np.ndarray]],
                       mapper: NameMapper) -> None:
    """Refuse (ConfigError) a bag that cannot be the configured array, before any output:
    sensor ids that no message carries, or no message the engine could use at all (an
    unknown extra name or a short velocity[] in every one). An FDI over such data would
    claim full redundancy over nothing."""
    ids = mapper.sensor_ids
    seen: set[str] = set()
    usable = 0
    kinds: dict[str, str] = {}
    # one look per distinct set of names (a bag has a handful), then a length check
    plans: dict[tuple[str, ...], int] = {}  # names -> their count if usable, else -1
    for _, names, values in epochs:
        key = tuple(names)
        size = plans.get(key)
        if size is None:
            seen.update(key)
            m, problem, kind = mapper.to_array(key, np.zeros(len(key)))
            size = plans[key] = len(key) if m is not None else -1
            if m is None:
                kinds.setdefault(kind, problem)
        if size < 0:
            continue
        if len(values) == size:
            usable += 1
        elif "wrong_length" not in kinds:
            kinds["wrong_length"] = mapper.to_array(key, values)[1]
    never = [s for s in ids if s not in seen]
    if never:
        extra = sorted(seen - set(ids))
        raise ConfigError(
            f"readings do not match sensor_ids: sensor ids never in the bag: "
            f"{', '.join(never)} (the bag's names: "
            f"{', '.join(sorted(seen)) or 'none'}"
            + (f"; not in sensor_ids: {', '.join(extra)}" if extra else "") + ")")
    if not usable:
        why = "; ".join(f"{problem}" for problem in kinds.values())
        raise ConfigError(f"readings do not match sensor_ids: no message of the bag can be "
                          f"used ({why})")


def replay(
    input_bag: Path,
    config: FdiConfig,
    *,
    output: Path | None = None,
    overwrite: bool = False,
    node_name: str = "fdi_node",
    diagnostics_rate: float = 10.0,
    keep_rates: bool = False,
    statistics: str = "diagnostics",
) -> ReplayResult:
    """Process every epoch of `input_bag` in stamp order; optionally write fdi_node's topics
    (`statistics`: when ``fdi/statistics`` is written, one of ``STATISTICS_MODES``)."""
    truncation: list[str] = []
    epochs = load_epochs(input_bag, config.rates_topic, truncation)
    if not epochs:
        raise BagError(f"topic {config.rates_topic} in {input_bag} has no messages")
    mapper = NameMapper(config.sensor_ids)
    check_epochs_match(epochs, mapper)
    engine = FdiEngine(config)
    result = ReplayResult(summary={})
    writer = BagWriter(output, overwrite=overwrite) if output is not None else None
    input_problems = 0

    def run(bag: BagWriter | None) -> None:
        nonlocal input_problems
        outputs = None
        if bag is not None:
            for topic, msgtype in output_topics(statistics):
                bag.add_topic(topic, msgtype)
            outputs = FdiOutputs(engine, node_name, bag, diagnostics_rate, statistics)
        for stamp_ns, names, values in epochs:
            m, problem, kind = mapper.to_array(names, values)
            if m is None:
                res = engine.reject(stamp_ns, problem, kind)
            else:
                res = engine.step_array(stamp_ns, m)
            if not res.accepted:
                input_problems += 1
            if keep_rates and res.rate is not None:
                result.rates.append((res.stamp_ns, res.rate))
            if outputs is not None:
                outputs.epoch(res)

    if writer is not None:
        with writer as bag:
            run(bag)
    else:
        run(None)
    result.summary = engine.summary()
    if truncation:
        result.summary.update(truncated=True, warning=truncation[0])
    return result


def write_json(path: Path, summary: dict[str, Any]) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(summary, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def format_summary(summary: dict[str, Any]) -> str:
    lines = [f"{summary['samples']} epochs, sensors {', '.join(summary['sensor_ids'])}"]
    for ev in summary["events"]:
        who = ", ".join(ev["sensors"]) or "-"
        lines.append(f"  {ev['stamp']:.3f} s  sample {ev['sample']:>7}  {ev['kind']:<10} {who}")
    if not summary["events"]:
        lines.append("  no fault detected")
    lines.append(f"excluded: {', '.join(summary['excluded']) or 'none'}; "
                 f"redundancy mode: {summary['mode']}")
    if summary["rejected"]:
        lines.append("rejected epochs: " + ", ".join(f"{k} {v}" for k, v in
                                                     summary["rejected"].items()))
    measured = summary.get("measured_noise_stddev")
    if measured is not None:
        lines.append(f"noise: noise_stddev {summary['noise_stddev']:.3g} rad/s, measured from "
                     f"parity {measured:.3g} rad/s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=PROG, description=__doc__.splitlines()[0],
        epilog="exit status: " + " ".join(__doc__.split("Exit status:", 1)[1].split()))
    ap.add_argument("input_bag", type=Path, help="rosbag2 folder or .mcap file")
    ap.add_argument("--params-file", required=True, type=Path, help="ROS 2 parameter file")
    ap.add_argument("--output", type=Path, help="write /diagnostics and fdi/imu to this new bag")
    ap.add_argument("--events", type=Path, help="write the events JSON here")
    ap.add_argument("--node-name", default="fdi_node",
                    help="section of the parameter file to read, besides /** (default fdi_node)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    ap.add_argument("--statistics", choices=STATISTICS_MODES, default="diagnostics",
                    help="when to write the test statistics on fdi/statistics: with the "
                    "diagnostics (10 Hz and every event, the default), at every epoch (for "
                    "`plot`; slower) or never")
    ap.add_argument("-q", "--quiet", action="store_true", help="print no summary")
    args = ap.parse_args(argv)
    try:
        config = fdi_config_from_file(args.params_file, args.node_name)
        for w in config.warnings:
            print(f"{PROG}: warning: {w}", file=sys.stderr)
        if args.events:  # before the output bag is written: fail with nothing left behind
            check_writable(args.events, "--events")
        result = replay(args.input_bag, config, output=args.output, overwrite=args.overwrite,
                        node_name=args.node_name, statistics=args.statistics)
        if args.events:
            write_json(args.events, result.summary)
    except (BagError, ConfigError, OSError) as exc:
        fail(PROG, str(exc))
    if not args.quiet:
        print(format_summary(result.summary))
    if result.summary.get("noise_warning"):
        print(f"{PROG}: warning: {result.summary['noise_warning']}", file=sys.stderr)
    if result.summary.get("truncated"):
        print(f"{PROG}: warning: {result.summary['warning']}; exit status {EXIT_TRUNCATED}",
              file=sys.stderr)
        return EXIT_TRUNCATED
    return 0


if __name__ == "__main__":
    sys.exit(main())
