"""simulate: write a scenario straight to a rosbag2 MCAP bag, without ROS running.

    simulate --params-file SCENARIO.yaml --output BAG [--truth TRUTH.json]

The bag holds `imu_array/rates` (sensor_msgs/JointState, the contract's input), the true
body rate on `sim/truth` (sensor_msgs/Imu) and the injected faults on `sim/faults`
(diagnostic_msgs/DiagnosticArray, at 1 Hz and at every fault start), the same topics
`simulator_node` publishes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import ConfigError, first_paragraph
from ..io.bags import (
    DIAGNOSTIC_ARRAY_TYPE,
    IMU_TYPE,
    JOINT_STATE_TYPE,
    BagError,
    BagWriter,
    diagnostic_array,
    imu,
    joint_state,
)
from ..io.jsonio import write_json
from ..io.threads import one_blas_thread
from ..nodes.specs import (
    read_elsewhere,
)
from ..sim.fault_reports import fault_report_samples, fault_statuses
from ..sim.imu_streams import arrivals
from ..sim.scenario import Scenario
from ..sim.sensor_model import Simulation
from ..topics import FAULTS_TOPIC, RATES_TOPIC, TRUTH_TOPIC
from .common import fail, load_params

PROG = "simulate"


def load_scenario(
    path: str | Path, node_name: str = "simulator_node"
) -> tuple[Scenario, list[str]]:
    params = load_params(path, [node_name, "simulate"])
    return Scenario.from_parameters(params, base_dir=Path(path).resolve().parent,
                                    ignore=read_elsewhere("simulate"))


def truth_record(scenario: Scenario) -> dict[str, Any]:
    errors = scenario.draw_errors()
    return {
        "sensor_ids": list(scenario.geometry.sensor_ids),
        "start_time": scenario.start_time,
        "rate_hz": scenario.rate_hz,
        "duration": scenario.duration,
        "faults": [
            {"sensor": f.sensor, "kind": f.kind, "start": scenario.start_time + f.start,
             "magnitude": f.magnitude,
             "end": None if f.end is None else scenario.start_time + f.end}
            for f in scenario.faults
        ],
        "errors": {
            "scale_factor": errors.scale_factor.tolist(),
            "misalignment": errors.misalignment.tolist(),
            "bias": errors.bias.tolist(),
        },
    }


def write_scenario_bag(scenario: Scenario, output: Path, *, overwrite: bool = False) -> int:
    """Generate the run and write it; returns the number of epochs (of an IMU scenario:
    the IMUs' samples)."""
    sim = scenario.run()
    stamps = scenario.stamps_ns(sim.t)
    ids = list(scenario.geometry.sensor_ids)
    frame = scenario.frame_id
    zero_cov = np.zeros(9)
    reports = set(fault_report_samples(scenario, sim.t))
    if scenario.imus is not None:
        return _write_imus_bag(scenario, sim, stamps, reports, output, overwrite)
    with BagWriter(output, overwrite=overwrite) as bag:
        bag.add_topic(RATES_TOPIC, JOINT_STATE_TYPE)
        bag.add_topic(TRUTH_TOPIC, IMU_TYPE)
        bag.add_topic(FAULTS_TOPIC, DIAGNOSTIC_ARRAY_TYPE)
        for j, ns in enumerate(stamps.tolist()):
            bag.write(RATES_TOPIC, ns, joint_state(ns, frame, ids, sim.readings[j]))
            bag.write(TRUTH_TOPIC, ns, imu(ns, frame, sim.truth[j], zero_cov))
            if j in reports:
                bag.write(FAULTS_TOPIC, ns,
                          diagnostic_array(ns, fault_statuses(scenario, float(sim.t[j]))))
    return len(stamps)


def _write_imus_bag(scenario: Scenario, sim: Simulation, stamps: np.ndarray,
                    reports: set[int], output: Path, overwrite: bool) -> int:
    """An IMU scenario's bag: each IMU's sensor_msgs/Imu topic (frame_id its name), as
    its driver would publish it, and the truth and the faults at the simulation's rate;
    the messages in stamp order (a recording's)."""
    streams = scenario.imu_streams(sim)
    zero_cov = np.zeros(9)
    frame = scenario.frame_id
    with BagWriter(output, overwrite=overwrite) as bag:
        for st in streams:
            bag.add_topic(st.topic, IMU_TYPE)
        bag.add_topic(TRUTH_TOPIC, IMU_TYPE)
        bag.add_topic(FAULTS_TOPIC, DIAGNOSTIC_ARRAY_TYPE)
        items = [(s, 0, i, j) for s, i, j in arrivals(streams)]
        items += [(int(ns), 1, -1, j) for j, ns in enumerate(stamps.tolist())]
        items.sort()
        for ns, kind, i, j in items:
            if kind == 0:
                st = streams[i]
                bag.write(st.topic, ns, imu(ns, st.name, st.rates[j], zero_cov))
                continue
            bag.write(TRUTH_TOPIC, ns, imu(ns, frame, sim.truth[j], zero_cov))
            if j in reports:
                bag.write(FAULTS_TOPIC, ns,
                          diagnostic_array(ns, fault_statuses(scenario, float(sim.t[j]))))
    return sum(st.stamps_ns.size for st in streams)


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--params-file", required=True, type=Path, help="scenario parameter file")
    ap.add_argument("--output", required=True, type=Path, help="bag folder to create")
    ap.add_argument("--truth", type=Path, help="also write the ground truth as JSON here")
    ap.add_argument("--node-name", default="simulator_node",
                    help="section of the parameter file to read, besides /**")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    args = ap.parse_args(argv)
    try:
        scenario, warnings = load_scenario(args.params_file, args.node_name)
        for w in warnings:
            print(f"{PROG}: warning: {w}", file=sys.stderr)
        n = write_scenario_bag(scenario, args.output, overwrite=args.overwrite)
        if args.truth:
            write_json(args.truth, truth_record(scenario))
    except (BagError, ConfigError, OSError, ValueError) as exc:
        fail(PROG, str(exc))
    if scenario.imus is not None:
        print(f"{PROG}: wrote {n} samples of {len(scenario.imus.topics)} IMUs to {args.output}")
    else:
        print(f"{PROG}: wrote {n} epochs of {scenario.geometry.n} gyros to {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
