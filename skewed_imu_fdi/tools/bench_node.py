"""bench_node: fdi_node fed at 1 kHz over DDS: messages lost, latency, CPU (not a test).

    python -m skewed_imu_fdi.tools.bench_node [--duration S] [--rate HZ] [--compensation on|off]
                                            [--executor events|single_threaded] [--json FILE]

Runs the installed simulator_node (the maneuvering six-gyro scenario of
config/scenarios/maneuvering_dodecahedron6.yaml, at --rate for --duration s, a bias fault at
a third of the run) into the installed fdi_node (compensation on by default), and watches
both from this process.

Stamp-to-publish latency is fdi_node's own account (its events file): every ``fdi/imu`` is
timed when published against its ``header.stamp``. Since simulator_node stamps epoch j with
start + j/rate and publishes it at that wall time, that is the latency from the sample's
time to the reconfigured rate going out, the simulator's lateness and the DDS hop included;
fdi_node splits it into the input's share (stamp to its take of the message) and its own
processing (take to publication). This process subscribes to ``fdi/imu`` as a user's
consumer would, counts what it receives and times each arrival against the stamp (one DDS
hop more), in a thread at a lower priority (nice 10) than the nodes it measures. CPU:
fdi_node's user + system time over the publishing interval, as a share of one core (from
/proc). Lost: epochs published but never taken by fdi_node, and fdi/imu messages fdi_node
published but this observer never received.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..core.config import first_paragraph
from ..io.params import load_parameter_file
from ..nodes.common import make_executor
from ..nodes.latency import summary_text
from ..nodes.specs import EXECUTORS
from .live_demo import Child, LiveError, executable, own_domain, package_prefix, ros_env

PROG = "bench_node"
SCENARIO = "maneuvering_dodecahedron6.yaml"
_STAMP = struct.Struct("<iI")
OBSERVER_NICE = 10  # the observer's niceness: below the nodes it measures
TICKS = os.sysconf("SC_CLK_TCK")


def wait_until_quiet(watcher: Watcher, timeout: float, quiet: float = 0.5) -> None:
    """Wait for the last fdi/imu messages: until none has come for `quiet` seconds (polled
    state of a watcher spinning in its own thread, bounded by `timeout`)."""
    deadline, seen, quiet_since = time.monotonic() + timeout, -1, time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - quiet_since < quiet:
        if watcher.out_count != seen:
            seen, quiet_since = watcher.out_count, time.monotonic()
        time.sleep(0.02)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def machine_ticks() -> tuple[int, int]:
    """(all, stolen) CPU ticks of the machine so far (Linux /proc/stat): the hypervisor's
    steal is time other guests took from this one's CPUs."""
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return sum(fields[:8]), fields[7] if len(fields) > 7 else 0


def steal_share(start: tuple[int, int], end: tuple[int, int]) -> float:
    """Share of the machine's CPU time stolen by the hypervisor between two machine_ticks."""
    total = end[0] - start[0]
    return (end[1] - start[1]) / total if total > 0 else 0.0


class Watcher:
    """Times the arrival of fdi/imu (raw: only the stamp is decoded), as a user's consumer of
    it would receive it."""

    def __init__(self, expected: int, nice: int = OBSERVER_NICE) -> None:
        # (stamp, arrival) in ns of every message, both from the system clock
        self.out = np.zeros((expected + 16, 2), dtype=np.int64)
        self.out_count = 0
        self._nice = nice
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        if not self._ready.wait(30.0) or self._error is not None:
            raise LiveError(f"the observer did not start: {self._error}")

    def _run(self) -> None:
        """In the observer's own thread, at a lower priority (`nice`; Linux gives each
        thread its own, and the DDS threads rclpy starts from here inherit it), so that it
        takes the nodes' CPU only when they leave some: set up, then spin."""
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import ExternalShutdownException
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu

        try:
            if self._nice:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self._nice)
            self._ctx = Context()
            rclpy.init(context=self._ctx)
            self._node = rclpy.create_node("bench_node_watcher", context=self._ctx)
            self._node.create_subscription(
                Imu, "fdi/imu", self._on_out,
                QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
            # the EventsExecutor: the observer costs less of the cores it shares
            self._executor = make_executor("events", self._ctx)
            self._executor.add_node(self._node)
        except BaseException as exc:  # reported by __init__
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            while self._ctx.ok():
                self._executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            pass

    def _on_out(self, data: bytes) -> None:
        now = time.time_ns()
        i = self.out_count
        if i < self.out.shape[0]:
            sec, nanosec = _STAMP.unpack_from(data, 4)  # header.stamp after the CDR header
            self.out[i] = sec * 1_000_000_000 + nanosec, now
        self.out_count += 1

    def latencies(self, skip_s: float = 0.0) -> np.ndarray:
        """Stamp to fdi/imu arrival of every message received, s; those with stamps in the
        first `skip_s` seconds left out."""
        out = self.out[: min(self.out_count, self.out.shape[0])]
        if len(out):
            out = out[out[:, 0] >= out[:, 0].min() + int(skip_s * 1e9)]
        return (out[:, 1] - out[:, 0]) / 1e9

    def close(self) -> None:
        self._ctx.try_shutdown()
        self._thread.join(timeout=5.0)
        self._executor.shutdown()


def write_params(path: Path, rate: float, duration: float, compensation: str,
                 executor: str = "events") -> Path:
    src = package_prefix() / "share" / "skewed_imu_fdi" / "config" / "scenarios" / SCENARIO
    params = load_parameter_file(src)
    params.update(rate_hz=float(rate), duration=float(duration), compensation=compensation,
                  fault_starts=[round(duration / 3.0, 3)], executor=executor)
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return path


def percentiles(x: np.ndarray) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if not x.size:
        return {}
    p50, p99 = np.percentile(x, [50, 99]) * 1e3
    return {"p50_ms": float(p50), "p99_ms": float(p99), "max_ms": float(x.max() * 1e3),
            "count": int(x.size)}


def run(duration: float, rate: float, compensation: str, echo: bool,
        executor: str = "events") -> dict[str, Any]:
    env = ros_env()
    log = print if echo else None
    with tempfile.TemporaryDirectory(prefix="bench_node.") as tmp:
        params = write_params(Path(tmp) / "params.yaml", rate, duration, compensation,
                              executor)
        events = Path(tmp) / "events.json"
        epochs = int(round(rate * duration))
        watcher = Watcher(epochs)
        children: list[Child] = []
        try:
            fdi = Child("fdi_node", [str(executable("fdi_node")), "--ros-args", "--params-file",
                                     str(params), "-p", f"events_file:={events}"], env, log)
            children.append(fdi)
            fdi.wait_for("listening on", 30.0)
            sim = Child("simulator_node", [str(executable("simulator_node")), "--ros-args",
                                           "--params-file", str(params),
                                           "-p", "wait_for_subscribers:=2",
                                           "-p", "wait_for_sim_topics:=false"], env, log)
            children.append(sim)
            sim.wait_for(r"publishing \d+ epochs from", 60.0, (fdi,))
            cpu0, sim_cpu0, t0 = cpu_seconds(fdi.proc.pid), cpu_seconds(sim.proc.pid), \
                time.monotonic()
            ticks0 = machine_ticks()
            sim.wait_for(r"published \d+ of", duration + 120.0, (fdi,))
            cpu1, sim_cpu1, t1 = cpu_seconds(fdi.proc.pid), cpu_seconds(sim.proc.pid), \
                time.monotonic()
            ticks1 = machine_ticks()
            m = sim.find(r"published (\d+) of (\d+) epochs in ([\d.]+) s \(at worst ([\d.]+) ms")
            assert m is not None
            published = int(m.group(1))
            sim.proc.wait(30.0)
            wait_until_quiet(watcher, 10.0)
            fdi.stop()
            summary = json.loads(events.read_text())
        finally:
            for c in children:
                if c.proc.poll() is None:
                    c.stop()
            watcher.close()
    wall = t1 - t0
    lat, late = watcher.latencies(), watcher.latencies(skip_s=5.0)
    out = {
        "command": " ".join([f"python -m skewed_imu_fdi.tools.{PROG}", "--duration",
                             f"{duration:g}", "--rate", f"{rate:g}", "--compensation", compensation]
                            + ([] if executor == "events" else ["--executor", executor])),
        "executor": executor,
        "rate_hz": rate,
        "duration_s": duration,
        "compensation": compensation,
        "sensors": len(summary["sensor_ids"]),
        "published": published,
        "taken_by_fdi_node": summary["received"],
        "lost_to_fdi_node": published - summary["received"],
        "rejected": summary["rejected"],
        "fdi_imu_published": summary.get("published_rates"),
        "fdi_imu_received": watcher.out_count,
        "lost_fdi_imu": (summary["published_rates"] - watcher.out_count
                         if "published_rates" in summary else None),
        "events": [(e["kind"], e["sensors"]) for e in summary["events"]],
        "latency_stamp_to_publish": summary["latency"]["stamp_to_publish"],
        "latency_take_to_publish": summary["latency"]["take_to_publish"],
        "latency_stamp_to_take": summary["latency"]["stamp_to_take"],
        "latency_stamp_to_fdi_imu": percentiles(lat),
        "latency_stamp_to_fdi_imu_after_5s": percentiles(late),
        "simulator_worst_lateness_ms": float(m.group(4)),
        "fdi_node_cpu_share": (cpu1 - cpu0) / wall,
        "simulator_node_cpu_share": (sim_cpu1 - sim_cpu0) / wall,
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "steal_share": steal_share(ticks0, ticks1),
    }
    return out


LATENCY_LINES = {
    "latency_stamp_to_publish": "latency stamp -> fdi/imu publication (fdi_node's own account)",
    "latency_stamp_to_take": "  the input's share, stamp -> fdi_node's take",
    "latency_take_to_publish": "  fdi_node's processing, take -> publication",
}


def latency_lines(r: dict[str, Any], more: dict[str, str]) -> list[str]:
    """The report's latency lines: fdi_node's account, then `more` (key: label)."""
    return [f"  {label}: {summary_text(r[key])}"
            for key, label in {**LATENCY_LINES, **more}.items()]


def format_report(r: dict[str, Any]) -> str:
    lines = [
        f"command: {r['command']}",
        f"fdi_node fed at {r['rate_hz']:g} Hz, n = {r['sensors']}, compensation "
        f"{r['compensation']}, executor {r['executor']}, {r['duration_s']:g} s "
        f"({r['cpus']} CPUs, load average "
        f"{r['load_average_1min']:.2f} at the end, {100 * r['steal_share']:.1f} % of the CPU "
        "time stolen by the hypervisor)",
        f"  epochs published {r['published']}, taken by fdi_node {r['taken_by_fdi_node']}: "
        f"lost {r['lost_to_fdi_node']}; rejected {sum(r['rejected'].values())}",
        f"  fdi/imu published {r['fdi_imu_published']}, received {r['fdi_imu_received']}: "
        f"lost {r['lost_fdi_imu']}",
        "  events: " + ("; ".join(f"{k} {','.join(s)}" for k, s in r["events"]) or "none"),
        *latency_lines(r, {
            "latency_stamp_to_fdi_imu": "at this observer, stamp -> fdi/imu arrival",
            "latency_stamp_to_fdi_imu_after_5s":
                "  after the first 5 s (compensation calibrating)"}),
        f"  CPU: fdi_node {100 * r['fdi_node_cpu_share']:.1f} % of one core "
        f"(simulator_node {100 * r['simulator_node_cpu_share']:.1f} %); simulator at worst "
        f"{r['simulator_worst_lateness_ms']:.1f} ms behind its schedule",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("duration_arg", nargs="?", type=float, help="same as --duration")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of input (60)")
    ap.add_argument("--rate", type=float, default=1000.0, help="input rate, Hz (1000)")
    ap.add_argument("--compensation", choices=("on", "off"), default="on")
    ap.add_argument("--executor", choices=EXECUTORS, default="events",
                    help="fdi_node's executor parameter (events)")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("-v", "--verbose", action="store_true", help="echo the nodes' logs")
    args = ap.parse_args(argv)
    duration = args.duration_arg or args.duration
    try:
        with own_domain():
            report = run(duration, args.rate, args.compensation, args.verbose, args.executor)
    except (LiveError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    print(format_report(report))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
