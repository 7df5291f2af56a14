"""live: simulator_node, fdi_node and record together on one scenario, then a summary.

    live [--params-file SCENARIO.yaml] [--output DIR] [--quiet]

Starts the installed executables (``lib/skewed_imu_fdi/NAME`` of the package prefix, what
``ros2 run`` starts): fdi_node and record first, then simulator_node, which waits for its
subscribers. When the simulator has published the whole run and fdi_node has processed it,
fdi_node and record get SIGINT. The summary says which sensors were isolated when (from the
fault's start), the redundancy mode, and the rate error against the truth recorded in the
bag; the bag is replayed offline to check that it gives the live run's events. The bag stays
in DIR/bag (default out/live/bag) for ``replay``; fdi_node's events are in DIR/events.json.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..cli.common import fail
from ..cli.replay import fdi_config_from_file, replay
from ..cli.simulate import load_scenario
from ..core.config import ConfigError, first_paragraph
from ..core.reconfiguration import MODES
from ..io.bags import BagError, read_messages, stamp_to_ns
from ..nodes.latency import summary_text

PROG = "live"
PACKAGE = "skewed_imu_fdi"
DEFAULT_SCENARIO = "live_double_fault_dodecahedron6.yaml"
FDI_NODE = "fdi_node"
READY_TIMEOUT = 30.0  # s for the nodes to start and discover each other
STOP_TIMEOUT = 15.0  # s for a node to exit after SIGINT
DRAIN_TIMEOUT = 10.0  # s for fdi_node to process the last epochs
CHI2_3_99 = 11.344866730144373  # 99 % quantile of chi-square with 3 degrees of freedom

Echo = Callable[[str], None] | None


class LiveError(RuntimeError):
    """The live run could not be completed; the message is one line."""


def package_prefix() -> Path:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        raise LiveError(
            f"package {PACKAGE} is not installed in AMENT_PREFIX_PATH: build it and "
            "source install/setup.bash (./run setup does both)"
        ) from None


def executable(name: str) -> Path:
    """The installed executable, where ``ros2 run skewed_imu_fdi NAME`` finds it."""
    path = package_prefix() / "lib" / PACKAGE / name
    if not os.access(path, os.X_OK):
        raise LiveError(f"{path} is missing or not executable: rebuild the package")
    return path


def default_scenario() -> Path:
    """The live scenario installed in the package's share folder (else the source tree's)."""
    installed = package_prefix() / "share" / PACKAGE / "config" / "scenarios" / DEFAULT_SCENARIO
    if installed.is_file():
        return installed
    return Path(__file__).resolve().parents[2] / "config" / "scenarios" / DEFAULT_SCENARIO


def ros_env() -> dict[str, str]:
    """This environment, with DDS kept on loopback (ROS_DOMAIN_ID must be set)."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if "ROS_DOMAIN_ID" not in env:
        raise LiveError("ROS_DOMAIN_ID is not set")
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("RCUTILS_CONSOLE_OUTPUT_FORMAT", "[{severity}] {message}")
    return env


# ------------------------------------------------------------------------------ processes
class Child:
    """A child process whose output (stdout and stderr) is read line by line in a thread."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], echo: Echo) -> None:
        self.name = name
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._echo = echo
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1, env=env,
        )
        self._reader = threading.Thread(target=self._read, name=f"{name}-output", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
            if self._echo is not None:
                self._echo(f"  [{self.name}] {line}")
        with self._cond:
            self._cond.notify_all()

    def find(self, pattern: str) -> re.Match[str] | None:
        rx = re.compile(pattern)
        with self._cond:
            for line in self.lines:
                m = rx.search(line)
                if m:
                    return m
        return None

    def wait_for(self, pattern: str, timeout: float, others: tuple[Child, ...] = ()) -> str:
        """Wait for a line matching `pattern`; LiveError if it or one of `others` dies."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if rx.search(line):
                        return line
                seen = len(self.lines)
                for c in (self, *others):
                    # its last lines may still be in the pipe when it has exited
                    if c.proc.poll() is not None and not (c is self and
                                                          self._reader.is_alive()):
                        raise LiveError(f"{c.name} exited with status {c.proc.returncode}: "
                                        f"{c.tail()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LiveError(f"{self.name}: no '{pattern}' after {timeout:g} s")
                self._cond.wait(min(left, 0.1))

    def wait(self, timeout: float) -> int:
        """Its exit status once it has exited and every line it wrote has been read
        (subprocess.TimeoutExpired if it has not exited in time)."""
        rc = self.proc.wait(timeout)
        self._reader.join(timeout=5.0)
        return rc

    def tail(self, n: int = 3) -> str:
        with self._cond:
            return " | ".join(self.lines[-n:]) or "no output"

    def stop(self, timeout: float = STOP_TIMEOUT) -> int:
        """SIGINT, then wait; kill (and LiveError) if it does not exit in time."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise LiveError(f"{self.name} did not exit within {timeout:g} s of SIGINT") from None
        self._reader.join(timeout=5.0)
        return rc


class FdiProgress:
    """Watches fdi_node's /diagnostics from this process: how many epochs it has taken."""

    def __init__(self, node_name: str = FDI_NODE) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.samples = 0
        self._status = f"{node_name}: array"
        self._ctx = Context()
        rclpy.init(context=self._ctx)  # a private context: no signal handlers of rclpy's
        self._node = rclpy.create_node("live_demo_progress", context=self._ctx)
        self._node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, name="progress", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while self._ctx.ok():
                self._executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            pass

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            if st.name == self._status:
                for kv in st.values:
                    if kv.key == "samples":
                        self.samples = int(kv.value)

    def wait_for(self, samples: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while self.samples < samples:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)
        return True

    def close(self) -> None:
        self._ctx.try_shutdown()
        self._thread.join(timeout=5.0)
        self._executor.shutdown()


@dataclass
class LiveRun:
    """What a live run left behind."""

    params_file: Path
    bag: Path
    events_file: Path
    events: dict[str, Any]
    published: int
    processed: int
    logs: dict[str, list[str]] = field(default_factory=dict)


def run_live(params_file: Path, out_dir: Path, *, echo: Echo = print) -> LiveRun:
    """Run the three executables on `params_file`; the bag and events end up in `out_dir`."""
    scenario, _warnings = load_scenario(params_file)  # a bad file fails here, clearly
    env = ros_env()
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = out_dir / "bag"
    events_file = out_dir / "events.json"
    events_file.unlink(missing_ok=True)
    params = str(params_file)
    children: list[Child] = []
    progress = FdiProgress()

    def start(name: str, *args: str) -> Child:
        c = Child(name, [str(executable(name)), *args], env, echo)
        children.append(c)
        return c

    try:
        # record subscribes to the package's topics at once, and the simulator waits for
        # both subscribers of its rates (and for record's of sim/truth and sim/faults), so
        # the bag holds the run from its start
        rec = start("record", str(bag), "--overwrite")
        fdi = start("fdi_node", "--ros-args", "--params-file", params,
                    "-p", f"events_file:={events_file}")
        # fdi_node's outputs come once the rates do: record matched to them before
        for topic in ("/fdi/imu", "/diagnostics", "/fdi/statistics"):
            rec.wait_for(f"{topic}: matched ", READY_TIMEOUT, (fdi,))
        sim = start("simulator_node", "--ros-args", "--params-file", params,
                    "-p", "wait_for_subscribers:=2", "-p", "wait_for_sim_topics:=true")
        try:
            sim.proc.wait(READY_TIMEOUT + 2 * scenario.duration + 10.0)
        except subprocess.TimeoutExpired:
            raise LiveError("simulator_node did not finish in time") from None
        sim._reader.join(timeout=5.0)
        if sim.proc.returncode != 0:
            raise LiveError(f"simulator_node exited with status {sim.proc.returncode}: "
                            f"{sim.tail()}")
        m = sim.find(r"published (\d+) of (\d+) epochs")
        if m is None:
            raise LiveError(f"simulator_node did not report its run: {sim.tail()}")
        published = int(m.group(1))
        progress.wait_for(published, DRAIN_TIMEOUT)
        processed = progress.samples
        status = {c.name: c.stop() for c in (fdi, rec)}
        for name, rc in status.items():
            if rc != 0:
                c = fdi if name == "fdi_node" else rec
                raise LiveError(f"{name} exited with status {rc}: {c.tail()}")
    finally:
        for c in children:
            if c.proc.poll() is None:
                c.stop()
        progress.close()
    try:
        events = json.loads(events_file.read_text())
    except (OSError, ValueError) as exc:
        raise LiveError(f"fdi_node left no readable {events_file}: {exc}") from None
    return LiveRun(params_file, bag, events_file, events, published, processed,
                   {c.name: list(c.lines) for c in children})


# -------------------------------------------------------------------------------- summary
@dataclass
class RateError:
    epochs: int  # with both a rate and the truth
    rms: np.ndarray  # per axis, rad/s
    max_norm: float  # largest |error|, rad/s
    mean_d2: float  # mean of e' P^-1 e (3 expected)
    within_99: float  # share of epochs inside the 99 % ellipsoid


@dataclass
class Summary:
    sensors: list[str]
    rate_hz: float
    duration: float
    faults: list[dict[str, Any]]  # sensor, kind, start (stamp s), magnitude
    first_stamp: float
    recorded: int  # epochs of imu_array/rates in the bag
    events: list[dict[str, Any]]
    modes: list[tuple[float, str]]  # (stamp s, mode) at each change seen in /diagnostics
    final_mode: str
    excluded: list[str]
    rejected: dict[str, int]
    rate: RateError | None
    withheld: int  # epochs without a rate
    replay_same: bool
    replay_events: list[dict[str, Any]]


def _event_key(ev: dict[str, Any]) -> tuple[int, str, tuple[str, ...]]:
    return ev["sample"], ev["kind"], tuple(ev["sensors"])


def summarize(run: LiveRun) -> Summary:
    """Read the bag (faults, truth, rates, diagnostics), compare with a replay of it."""
    rates_stamps: list[int] = []
    truth: dict[int, np.ndarray] = {}
    est: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    faults: dict[str, dict[str, Any]] = {}
    modes: list[tuple[float, str]] = []
    array = f"{FDI_NODE}: array"
    topics = ["/imu_array/rates", "/sim/truth", "/sim/faults", "/fdi/imu", "/diagnostics"]
    for topic, _log, msg in read_messages(run.bag, topics):
        s = stamp_to_ns(msg.header.stamp)
        w = getattr(msg, "angular_velocity", None)
        if topic == "/imu_array/rates":
            rates_stamps.append(s)
        elif topic == "/sim/truth":
            truth[s] = np.array([w.x, w.y, w.z])
        elif topic == "/fdi/imu":
            cov = np.asarray(msg.angular_velocity_covariance, dtype=float).reshape(3, 3)
            est[s] = (np.array([w.x, w.y, w.z]), cov)
        elif topic == "/sim/faults":
            for st in msg.status:
                kv = {v.key: v.value for v in st.values}
                faults[st.hardware_id] = {"sensor": st.hardware_id, "kind": kv["type"],
                                          "start": float(kv["start"]),
                                          "magnitude": float(kv["magnitude"])}
        else:
            for st in msg.status:
                if st.name == array:
                    mode = {v.key: v.value for v in st.values}.get("redundancy mode")
                    if mode and (not modes or modes[-1][1] != mode):
                        modes.append((s / 1e9, mode))
    if not rates_stamps:
        raise LiveError(f"the bag {run.bag} holds no imu_array/rates")
    errors, d2 = [], []
    for s, (w, cov) in est.items():
        if s in truth:
            e = w - truth[s]
            errors.append(e)
            try:
                d2.append(float(e @ np.linalg.solve(cov, e)))
            except np.linalg.LinAlgError:
                d2.append(float("inf"))
    rate = None
    if errors:
        err = np.array(errors)
        d2a = np.array(d2)
        rate = RateError(len(errors), np.sqrt(np.mean(err**2, axis=0)),
                         float(np.max(np.linalg.norm(err, axis=1))), float(np.mean(d2a)),
                         float(np.mean(d2a <= CHI2_3_99)))
    config = fdi_config_from_file(run.params_file)
    offline = replay(run.bag, config).summary
    live = run.events
    same = ([_event_key(e) for e in offline["events"]] == [_event_key(e) for e in live["events"]]
            and offline["excluded"] == live["excluded"] and offline["samples"] == live["samples"])
    scenario, _ = load_scenario(run.params_file)
    return Summary(
        sensors=list(live["sensor_ids"]), rate_hz=scenario.rate_hz, duration=scenario.duration,
        faults=sorted(faults.values(), key=lambda f: (f["start"], f["sensor"])),
        first_stamp=min(rates_stamps) / 1e9, recorded=len(rates_stamps),
        events=list(live["events"]), modes=modes, final_mode=live["mode"],
        excluded=list(live["excluded"]), rejected=dict(live["rejected"]), rate=rate,
        withheld=len(rates_stamps) - len(est), replay_same=same,
        replay_events=list(offline["events"]),
    )


def format_summary(run: LiveRun, s: Summary) -> str:
    t0 = s.first_stamp
    fault_t = min((f["start"] for f in s.faults), default=None)
    lines = [f"live run: {len(s.sensors)} gyros at {s.rate_hz:g} Hz for {s.duration:g} s"]
    for f in s.faults:
        lines.append(f"  injected: {f['kind']} fault on {f['sensor']} ({f['magnitude']:.3g}) "
                     f"at t = {f['start'] - t0:.3f} s")
    if not s.faults:
        lines.append("  injected: no fault")
    lost = run.published - s.recorded
    lines.append(f"epochs: {run.published} published, {s.recorded} recorded, "
                 f"{run.events['samples']} taken by fdi_node ({lost} lost on the way to the bag, "
                 f"{run.published - run.events['samples']} to fdi_node), "
                 f"{sum(s.rejected.values())} rejected")
    lat = run.events.get("latency", {}).get("stamp_to_publish", {})
    if lat.get("count"):
        lines.append(f"fdi/imu latency from the input's stamp: {summary_text(lat)}")
    lines.append("events of fdi_node (t from the first epoch; delay after the fault start):")
    for ev in s.events:
        delay = "" if fault_t is None else f"  ({ev['stamp'] - fault_t:+.3f} s)"
        who = ", ".join(ev["sensors"]) or "-"
        lines.append(f"  t = {ev['stamp'] - t0:7.3f} s{delay}  {ev['kind']:<10} {who}")
    if not s.events:
        lines.append("  none")
    changes = [f"{m} at t = {t - t0:.3f} s" for t, m in s.modes[1:]]
    lines.append(f"redundancy mode: {s.modes[0][1] if s.modes else s.final_mode}"
                 + (" -> " + " -> ".join(changes) if changes else " throughout"))
    lines.append(f"  now: {s.final_mode} ({MODES[s.final_mode]}); excluded: "
                 f"{', '.join(s.excluded) or 'none'}")
    if s.rate is None:
        lines.append("rate: none published")
    else:
        r = s.rate
        rms = ", ".join(f"{x:.3g}" for x in r.rms)
        lines.append(f"rate error against sim/truth over {r.epochs} epochs ({s.withheld} without "
                     "a rate: fault detected, not yet isolated):")
        lines.append(f"  rms [x, y, z] = [{rms}] rad/s, largest |error| {r.max_norm:.3g} rad/s")
        lines.append(f"  normalised by the published covariance: mean e'P^-1e = {r.mean_d2:.2f} "
                     f"(3 expected), {100 * r.within_99:.1f} % inside the 99 % ellipsoid")
    if s.replay_same:
        lines.append("replay of the bag: the same events, samples and excluded sensors")
    else:
        lines.append("replay of the bag: DIFFERENT events: "
                     + "; ".join(f"{e['kind']} {','.join(e['sensors'])} at sample {e['sample']}"
                                 for e in s.replay_events))
    lines.append(f"bag: {run.bag}   events: {run.events_file}")
    lines.append(f"replay it: install/{PACKAGE}/lib/{PACKAGE}/replay {run.bag} "
                 f"--params-file {run.params_file}")
    return "\n".join(lines)


@contextmanager
def own_domain() -> Iterator[None]:
    """Keep DDS on loopback; take a free ROS_DOMAIN_ID if none is set."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if "ROS_DOMAIN_ID" in os.environ:
        yield
        return
    import domain_coordinator

    with domain_coordinator.domain_id() as domain:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        try:
            yield
        finally:
            del os.environ["ROS_DOMAIN_ID"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--params-file", type=Path,
                    help=f"scenario parameter file (default: the installed {DEFAULT_SCENARIO})")
    ap.add_argument("--output", type=Path, default=Path("out/live"),
                    help="folder for the bag and the events (default out/live)")
    ap.add_argument("-q", "--quiet", action="store_true", help="do not echo the nodes' logs")
    args = ap.parse_args(argv)
    try:
        with own_domain():
            params = (args.params_file or default_scenario()).resolve()
            print(f"{PROG}: scenario {params}, ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}",
                  flush=True)
            run = run_live(params, args.output, echo=None if args.quiet else print)
            print(format_summary(run, summarize(run)))
    except KeyboardInterrupt:
        fail(PROG, "interrupted")
    except (LiveError, BagError, ConfigError, OSError) as exc:
        fail(PROG, str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
