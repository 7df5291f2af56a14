"""soak: fdi_node at 1 kHz for minutes: resident memory, messages lost, latency (not a test).

    python -m skewed_imu_fdi.tools.soak [--minutes M] [--rate HZ] [--warmup S] [--json FILE]

bench_node's set-up (imported, not copied): the installed simulator_node publishes the
maneuvering six-gyro scenario (config/scenarios/maneuvering_dodecahedron6.yaml: sensor
errors, compensation on, a bias fault on gyro_2 at a third of the run) at --rate for
--minutes into the installed fdi_node, and bench_node's Watcher times every
``imu_array/rates`` and ``fdi/imu`` message against its stamp. Resident memory is fdi_node's
VmRSS (/proc/PID/status), sampled every --sample-every s: "start" is the first sample after
--warmup s of publishing (imports, first allocations and the start-up calibration done),
"end" the last one before the simulator stops; growth = end - start (target < 5 MB).
Lost: epochs published but never taken by fdi_node, and fdi/imu messages published but not
received. Every process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a
ROS_DOMAIN_ID of its own (domain_coordinator), as bench_node does.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import first_paragraph
from .bench_node import (
    Watcher,
    cpu_seconds,
    latency_lines,
    machine_ticks,
    percentiles,
    steal_share,
    wait_until_quiet,
    write_params,
)
from .live_demo import Child, LiveError, executable, own_domain, ros_env

PROG = "soak"
GROWTH_TARGET_MB = 5.0


def rss_kib(pid: int) -> int:
    """Resident set size of a process, KiB (VmRSS of /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise LiveError(f"no VmRSS for process {pid}")


def run(minutes: float, rate: float, warmup: float, sample_every: float,
        echo: bool) -> dict[str, Any]:
    env = ros_env()
    log = print if echo else None
    duration = 60.0 * minutes
    with tempfile.TemporaryDirectory(prefix="soak.") as tmp:
        params = write_params(Path(tmp) / "params.yaml", rate, duration, "on")
        events = Path(tmp) / "events.json"
        epochs = int(round(rate * duration))
        watcher = Watcher(epochs)
        children: list[Child] = []
        samples: list[tuple[float, int]] = []  # (s since publishing started, KiB)
        try:
            fdi = Child("fdi_node", [str(executable("fdi_node")), "--ros-args", "--params-file",
                                     str(params), "-p", f"events_file:={events}"], env, log)
            children.append(fdi)
            fdi.wait_for("listening on", 30.0)
            rss_idle = rss_kib(fdi.proc.pid)
            sim = Child("simulator_node", [str(executable("simulator_node")), "--ros-args",
                                           "--params-file", str(params),
                                           "-p", "wait_for_subscribers:=2",
                                           "-p", "wait_for_sim_topics:=false"], env, log)
            children.append(sim)
            sim.wait_for(r"publishing \d+ epochs from", 120.0, (fdi,))
            pub = _watch_publishing(sim, fdi, warmup, sample_every, samples)
            m = sim.find(r"published (\d+) of (\d+) epochs in ([\d.]+) s \(at worst ([\d.]+) ms")
            if m is None:
                raise LiveError("simulator_node stopped before it finished publishing")
            published = int(m.group(1))
            sim.proc.wait(60.0)
            wait_until_quiet(watcher, 20.0)
            fdi.stop()
            summary = json.loads(events.read_text())
        finally:
            for c in children:
                if c.proc.poll() is None:
                    c.stop()
            watcher.close()
    return _report(minutes, rate, warmup, samples, rss_idle, published, summary, watcher,
                   float(m.group(4)), pub)


@dataclass
class _Publishing:
    """What was measured while simulator_node published."""

    t0: float
    t1: float
    cpu0: float
    cpu1: float
    ticks0: Any
    ticks1: Any
    rss_end: int


def _watch_publishing(sim: Child, fdi: Child, warmup: float, sample_every: float,
                      samples: list[tuple[float, int]]) -> _Publishing:
    """Sample fdi_node's resident memory until simulator_node says it has published all."""
    t0 = time.monotonic()
    cpu0 = cpu_seconds(fdi.proc.pid)
    ticks0 = machine_ticks()
    next_sample = warmup
    while sim.find(r"published \d+ of") is None:
        if sim.proc.poll() is not None or fdi.proc.poll() is not None:
            break
        now = time.monotonic() - t0
        if now >= next_sample:
            samples.append((now, rss_kib(fdi.proc.pid)))
            next_sample += sample_every
        time.sleep(0.2)
    t1 = time.monotonic()
    pub = _Publishing(t0, t1, cpu0, cpu_seconds(fdi.proc.pid), ticks0, machine_ticks(),
                      rss_kib(fdi.proc.pid))
    samples.append((t1 - t0, pub.rss_end))
    return pub


def _report(minutes: float, rate: float, warmup: float, samples: list[tuple[float, int]],
            rss_idle: int, published: int, summary: dict[str, Any], watcher: Watcher,
            lateness_ms: float, pub: _Publishing) -> dict[str, Any]:
    """The soak's figures: memory growth after the warm-up, losses, latency, CPU."""
    rss_end = pub.rss_end
    after = [kib for t, kib in samples if t >= warmup]
    start = after[0] if after else samples[0][1]
    growth_mb = (rss_end - start) / 1024.0
    t = np.array([s[0] for s in samples if s[0] >= warmup])
    k = np.array([s[1] for s in samples if s[0] >= warmup], dtype=float)
    slope = float(np.polyfit(t, k, 1)[0]) * 60.0 / 1024.0 if t.size >= 3 else None
    return {
        "command": " ".join([f"python -m skewed_imu_fdi.tools.{PROG}", "--minutes", f"{minutes:g}",
                             "--rate", f"{rate:g}", "--warmup", f"{warmup:g}"]),
        "rate_hz": rate, "minutes": minutes, "warmup_s": warmup, "compensation": "on",
        "sensors": len(summary["sensor_ids"]),
        "rss_idle_kib": rss_idle, "rss_start_kib": start, "rss_end_kib": rss_end,
        "rss_max_kib": max(kib for _, kib in samples), "rss_growth_mb": growth_mb,
        "rss_slope_mb_per_min": slope, "rss_samples": samples,
        "growth_target_mb": GROWTH_TARGET_MB, "growth_ok": growth_mb < GROWTH_TARGET_MB,
        "published": published, "taken_by_fdi_node": summary["received"],
        "lost_to_fdi_node": published - summary["received"],
        "rejected": summary["rejected"],
        "fdi_imu_published": summary.get("published_rates"),
        "fdi_imu_received": watcher.out_count,
        "lost_fdi_imu": (summary["published_rates"] - watcher.out_count
                         if "published_rates" in summary else None),
        "events": [(e["kind"], e["sensors"]) for e in summary["events"]],
        "latency_stamp_to_publish": summary["latency"]["stamp_to_publish"],
        "latency_stamp_to_take": summary["latency"]["stamp_to_take"],
        "latency_take_to_publish": summary["latency"]["take_to_publish"],
        "latency_stamp_to_fdi_imu": percentiles(watcher.latencies()),
        "simulator_worst_lateness_ms": lateness_ms,
        "publishing_s": pub.t1 - pub.t0,
        "fdi_node_cpu_share": (pub.cpu1 - pub.cpu0) / (pub.t1 - pub.t0),
        "cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0],
        "steal_share": steal_share(pub.ticks0, pub.ticks1),
    }


def format_report(r: dict[str, Any]) -> str:
    slope = r["rss_slope_mb_per_min"]
    lines = [
        f"command: {r['command']}",
        f"fdi_node fed at {r['rate_hz']:g} Hz for {r['minutes']:g} min, n = {r['sensors']}, "
        f"compensation on ({r['cpus']} CPUs, load average {r['load_average_1min']:.2f} at the "
        f"end, {100 * r['steal_share']:.1f} % of the CPU time stolen by the hypervisor)",
        f"  resident memory (VmRSS): {r['rss_start_kib'] / 1024:.1f} MB after "
        f"{r['warmup_s']:g} s, {r['rss_end_kib'] / 1024:.1f} MB at the end, growth "
        f"{r['rss_growth_mb']:+.2f} MB (target < {r['growth_target_mb']:g} MB: "
        f"{'met' if r['growth_ok'] else 'NOT met'}); max {r['rss_max_kib'] / 1024:.1f} MB"
        + ("" if slope is None else f", trend {slope:+.3f} MB/min")
        + f"; idle before input {r['rss_idle_kib'] / 1024:.1f} MB",
        f"  epochs published {r['published']}, taken by fdi_node {r['taken_by_fdi_node']}: "
        f"lost {r['lost_to_fdi_node']}; rejected {sum(r['rejected'].values())}",
        f"  fdi/imu published {r['fdi_imu_published']}, received {r['fdi_imu_received']}: "
        f"lost {r['lost_fdi_imu']}",
        "  events: " + ("; ".join(" ".join([k, *s[:1], *(f",{x}" for x in s[1:])]).replace(
            " ,", ",") for k, s in r["events"]) or "none"),
    ]
    lines += latency_lines(r, {"latency_stamp_to_fdi_imu":
                               "at an observer, stamp -> fdi/imu arrival"})
    lines.append(f"  CPU: fdi_node {100 * r['fdi_node_cpu_share']:.1f} % of one core; simulator "
                 f"at worst {r['simulator_worst_lateness_ms']:.1f} ms behind its schedule")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--minutes", type=float, default=10.0, help="minutes of input (10)")
    ap.add_argument("--rate", type=float, default=1000.0, help="input rate, Hz (1000)")
    ap.add_argument("--warmup", type=float, default=10.0,
                    help="s of publishing before the start figure of memory (10)")
    ap.add_argument("--sample-every", type=float, default=10.0,
                    help="s between memory samples (10)")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("-v", "--verbose", action="store_true", help="echo the nodes' logs")
    args = ap.parse_args(argv)
    if args.minutes <= 0 or args.rate <= 0 or args.warmup < 0 or args.sample_every <= 0:
        ap.error("--minutes, --rate and --sample-every must be positive, --warmup >= 0")
    if args.warmup >= 60.0 * args.minutes:
        ap.error("--warmup must be shorter than the run")
    try:
        with own_domain():
            report = run(args.minutes, args.rate, args.warmup, args.sample_every, args.verbose)
    except (LiveError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    print(format_report(report))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
