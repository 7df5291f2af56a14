"""The nodes driven with the real `ros2` command, as a user drives them: `ros2 run … --help`,
`ros2 param dump/get/set`, `ros2 topic echo --once`, `ros2 lifecycle set`, `ros2 pkg
executables`. The command is Jazzy's own (../shared/vendor, installed by `./run setup`);
without it these tests skip, saying so. Every call runs without the ros2 daemon, in the
test's own domain on loopback."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import SCENARIOS, isolated_context, overrides
from test_package import EXECUTABLES

from helpers import geometry_params
from skewed_imu_fdi.nodes.fdi_node import FdiLifecycleNode, FdiNode
from skewed_imu_fdi.nodes.imu_array_adapter import ImuArrayAdapter
from skewed_imu_fdi.nodes.simulator_node import SimulatorNode
from skewed_imu_fdi.tools.live_demo import ros_env

REPO = Path(__file__).resolve().parents[1]
VENDOR = REPO.parent / "shared" / "vendor"
ROS2 = shutil.which("ros2")
SIGMA = 1e-4
CALL_TIMEOUT = 30.0  # s for one ros2 call to find the node and answer
#: s for one `lifecycle set`: a request lost before the node's service matched the caller
#: is not answered, and is made again sooner than a read
SET_TIMEOUT = 15.0
STOP_TIMEOUT = 15.0  # s for a node to exit on Ctrl-C

if not VENDOR.is_dir() and ROS2 is None:
    pytest.skip("the real ros2 command comes from ../shared/vendor, which is not here",
                allow_module_level=True)
if ROS2 is None:
    pytest.fail("../shared/vendor is here but ros2 is not installed: run ./run setup",
                pytrace=False)

#: per executable: its node's name, its parameters, and the class that declares the same
#: ones (fdi_lifecycle_node's node is /fdi_node, as the contract names it)
NODES: dict[str, tuple[str, dict[str, Any], Callable[..., Node]]] = {
    "fdi_node": ("fdi_node", {**geometry_params("dodecahedron6"), "noise_stddev": SIGMA},
                 FdiNode),
    "fdi_lifecycle_node": ("fdi_node", {}, FdiLifecycleNode),
    "imu_array_adapter": ("imu_array_adapter", {
        "imu_topics": ["imu/a", "imu/b", "imu/c"], "imu_names": ["a", "b", "c"],
        "imu_orientations": [0.0, 0.0, 0.0, 1.0] * 3, "noise_stddev": SIGMA},
        ImuArrayAdapter),
}
SIMULATOR_FILE = SCENARIOS / "healthy_dodecahedron6.yaml"


def ros2(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """One ros2 call; again while it has not found the node (without the daemon each call
    discovers afresh, in half a second) or has not answered: a service call whose request
    reached the node before the node's reply writer had matched the caller waits for ever
    (the calls here read, or are checked by reading, so a second one is safe)."""
    deadline = time.monotonic() + 3 * CALL_TIMEOUT
    while True:
        try:
            out = subprocess.run([ROS2, *args], capture_output=True, text=True,
                                 env=ros_env(), timeout=CALL_TIMEOUT, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            if time.monotonic() > deadline:
                raise
            continue
        if "Node not found" not in out.stderr or time.monotonic() > deadline:
            break
    if check:
        assert out.returncode == 0, f"ros2 {' '.join(args)}: {out.stdout}{out.stderr}"
    return out


def lifecycle_set(node: str, transition: str, state: str) -> None:
    """`ros2 lifecycle set`, then `ros2 lifecycle get` says `state`. A set without an answer
    (above) is read from the state the node is in, and made again while it has not been
    taken; if it never is, the failure says what each unanswered set had printed and which
    of the node's lifecycle services the graph shows."""
    deadline = time.monotonic() + 3 * CALL_TIMEOUT
    unanswered: list[str] = []
    while True:
        try:
            out = subprocess.run([ROS2, "lifecycle", "set", "--no-daemon", node, transition],
                                 capture_output=True, text=True, env=ros_env(),
                                 timeout=SET_TIMEOUT, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired as exc:
            unanswered.append(f"{exc.stdout!r} {exc.stderr!r}")
            got = ros2("lifecycle", "get", "--no-daemon", node).stdout
            if got.startswith(state) or time.monotonic() > deadline:
                break
            continue  # not taken: again
        if "Node not found" not in out.stderr or time.monotonic() > deadline:
            assert "Transitioning successful" in out.stdout, \
                f"{transition}: {out.stdout}{out.stderr}"
            break
    got = ros2("lifecycle", "get", "--no-daemon", node).stdout
    if not got.startswith(state):
        services = ros2("service", "list", "--no-daemon", check=False).stdout.split()
        raise AssertionError(
            f"after {transition}: {got.strip()}; {len(unanswered)} sets unanswered within "
            f"{SET_TIMEOUT:g} s each (their output: {unanswered}); the graph's services of "
            f"{node}: {[s for s in services if s.startswith(node + '/')]}")


def ros2_until(args: list[str], ready: Callable[[subprocess.CompletedProcess[str]], bool],
               what: str) -> subprocess.CompletedProcess[str]:
    """Call ros2 until `ready` holds for its answer (discovery takes its time, and without
    the daemon each call discovers afresh)."""
    deadline = time.monotonic() + CALL_TIMEOUT
    while True:
        out = ros2(*args, check=False)
        if ready(out):
            return out
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: ros2 {' '.join(args)} gave {out.stdout}{out.stderr}")


def params_file(path: Path, node: str, params: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump({node: {"ros__parameters": params}}), encoding="utf-8")
    return path


@pytest.fixture
def running(ros_domain_id: int, tmp_path: Path) -> Iterator[Callable[..., Path]]:
    """Start `ros2 run skewed_imu_fdi EXE --ros-args …` in a process group of its own (its
    output in a file, whose path it returns); stopped at the end as Ctrl-C stops it: SIGINT
    to the group (`ros2 run` leaves the signal to its child)."""
    children: list[tuple[subprocess.Popen[bytes], Path]] = []

    def start(exe: str, *ros_args: str) -> Path:
        log = tmp_path / f"{exe}.{len(children)}.log"
        with log.open("wb") as out:
            proc = subprocess.Popen([ROS2, "run", "skewed_imu_fdi", exe, "--ros-args",
                                     *ros_args], stdin=subprocess.DEVNULL, stdout=out,
                                    stderr=subprocess.STDOUT, env=ros_env(),
                                    start_new_session=True)
        children.append((proc, log))
        return log

    yield start
    for proc, _log in children:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
    for proc, log in children:
        # the whole group, not `ros2 run` alone (which may return before its node has
        # exited): a node left over would share the next test's domain
        if not group_gone(proc, STOP_TIMEOUT):
            os.killpg(proc.pid, signal.SIGKILL)
            group_gone(proc, STOP_TIMEOUT)
            pytest.fail(f"{log.stem} did not stop on Ctrl-C: {log.read_text()[-500:]}")


def group_gone(proc: subprocess.Popen[bytes], timeout: float) -> bool:
    """Wait until every process of proc's group has exited."""
    deadline = time.monotonic() + timeout
    while True:
        proc.poll()  # reap the leader
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)


def declared(ros_domain_id: int, exe: str) -> dict[str, Any]:
    """The parameters the node declares with `params`, and their values (in-process)."""
    _node, params, cls = NODES[exe]
    with isolated_context(ros_domain_id) as ctx:
        n = cls(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                 for k, v in params.items()])
        try:
            return {name: p.value for name, p in n._parameters.items()}
        finally:
            n.destroy_node()


def same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """The dump's nesting of dotted names (qos_overrides./topic.…) undone."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def dump(node: str) -> dict[str, Any]:
    out = ros2_until(["param", "dump", "--no-daemon", "--timeout", "5", f"/{node}"],
                     lambda o: o.returncode == 0 and "ros__parameters" in o.stdout,
                     f"{node} to dump its parameters")
    return flat(yaml.safe_load(out.stdout)[f"/{node}"]["ros__parameters"])


@pytest.mark.parametrize("exe", sorted(NODES))
def test_param_dump_lists_every_declared_parameter_with_its_value(
        exe: str, ros_domain_id: int, running: Callable[..., Path], tmp_path: Path) -> None:
    node, params, _cls = NODES[exe]
    running(exe, "--params-file", str(params_file(tmp_path / "p.yaml", node, params)))
    want = declared(ros_domain_id, exe)
    got = dump(node)
    assert set(got) == set(want)
    assert [k for k in want if not same(got[k], want[k])] == []
    if exe == "fdi_node":
        assert got["sensor_groups"] == [] and got["design_rate_stddev"] == []
        assert got["noise_stddev"] == SIGMA


def test_param_dump_of_the_simulator(ros_domain_id: int, running: Callable[..., Path]
                                     ) -> None:
    running("simulator_node", "--params-file", str(SIMULATOR_FILE), "-p", "duration:=120.0")
    got = dump("simulator_node")
    with isolated_context(ros_domain_id) as ctx:
        n = SimulatorNode(context=ctx, parameter_overrides=overrides(
            SIMULATOR_FILE, "simulator_node", duration=0.05))
        try:
            names = set(n._parameters)
        finally:
            n.destroy_node()
    assert set(got) == names
    assert got["duration"] == 120.0 and got["fault_kinds"] == []


def test_param_get_and_set_as_a_user_does(running: Callable[..., Path], tmp_path: Path
                                          ) -> None:
    _node, params, _cls = NODES["fdi_node"]
    running("fdi_node", "--params-file",
            str(params_file(tmp_path / "p.yaml", "fdi_node", params)))
    out = ros2_until(["param", "get", "--no-daemon", "/fdi_node", "sensor_groups"],
                     lambda o: "String values are" in o.stdout, "sensor_groups")
    assert out.stdout.strip() == "String values are: []"
    out = ros2("param", "set", "--no-daemon", "/fdi_node", "diagnostics_rate", "5.0")
    assert "Set parameter successful" in out.stdout
    out = ros2("param", "get", "--no-daemon", "/fdi_node", "diagnostics_rate")
    assert out.stdout.strip() == "Double value is: 5.0"
    out = ros2("param", "set", "--no-daemon", "/fdi_node", "diagnostics_rate", "0.0",
               check=False)
    said = out.stdout + out.stderr
    assert "Setting parameter failed" in said and "diagnostics_rate" in said and "0.01" in said
    out = ros2("param", "describe", "--no-daemon", "/fdi_node", "diagnostics_rate")
    assert "one status in 100 s" in out.stdout  # the bound's reason, in its constraints
    out = ros2("param", "set", "--no-daemon", "/fdi_node", "isolation_error", "0.01",
               check=False)
    assert "read-only" in out.stdout + out.stderr
    assert ros2("param", "get", "--no-daemon", "/fdi_node", "diagnostics_rate"
                ).stdout.strip() == "Double value is: 5.0"


def _echo_fault_state(ready: Callable[[dict[str, dict[str, Any]]], bool] = lambda s: True,
                      what: str = "fdi/fault_state") -> dict[str, dict[str, Any]]:
    """`ros2 topic echo --once` of fdi/fault_state (latched), again until `ready` holds."""
    def parse(out: subprocess.CompletedProcess[str]) -> dict[str, dict[str, Any]] | None:
        if out.returncode != 0 or "status:" not in out.stdout:
            return None
        # the message from its first field on (echo may first say a message was lost)
        text = out.stdout[out.stdout.find("header:"):]
        msg = yaml.safe_load(text.split("\n---")[0])
        return {s["name"]: s for s in msg["status"]}

    out = ros2_until(["topic", "echo", "--once", "--no-daemon", "--timeout", "5",
                      "--qos-durability", "transient_local", "--qos-reliability", "reliable",
                      "/fdi/fault_state", "diagnostic_msgs/msg/DiagnosticArray"],
                     lambda o: (s := parse(o)) is not None and ready(s), what)
    state = parse(out)
    assert state is not None
    return state


def _values(status: dict[str, Any]) -> dict[str, str]:
    return {kv["key"]: kv["value"] for kv in status["values"]}


def test_topic_echo_once_shows_the_fault_state(running: Callable[..., Path], tmp_path: Path
                                               ) -> None:
    running("fdi_node", "--params-file", str(SIMULATOR_FILE))
    state = _echo_fault_state()
    ids = yaml.safe_load(SIMULATOR_FILE.read_text())["/**"]["ros__parameters"]["sensor_ids"]
    assert set(state) == {*ids, "array"}
    # before any input: stale, nothing healthy and nothing excluded
    assert state["array"]["message"] == "stale: no input yet on imu_array/rates", state["array"]
    assert all(_values(state[i])["state"] == "stale" for i in ids)
    assert _values(state["array"])["healthy"] == "0"
    assert _values(state["array"])["excluded"] == ""
    running("simulator_node", "--params-file", str(SIMULATOR_FILE), "-p", "duration:=120.0")
    state = _echo_fault_state(lambda s: _values(s["array"])["healthy"] == "6",
                              "six healthy gyros once the simulator publishes")
    values = _values(state["array"])
    assert values["redundancy_mode"] == "double_isolation", values
    assert values["excluded"] == "" and values["suspects"] == ""
    assert all(_values(state[i])["state"] == "healthy" for i in ids)


def test_lifecycle_set_through_its_transitions(running: Callable[..., Path],
                                               tmp_path: Path) -> None:
    params = {**geometry_params("dodecahedron6"), "noise_stddev": SIGMA}
    log = running("fdi_lifecycle_node", "--params-file",
                  str(params_file(tmp_path / "p.yaml", "fdi_node", params)))
    node = "/fdi_node"
    ros2_until(["lifecycle", "get", "--no-daemon", node],
               lambda o: o.returncode == 0 and "unconfigured" in o.stdout, "unconfigured")
    for transition, state in (("configure", "inactive"), ("activate", "active"),
                              ("deactivate", "inactive")):
        lifecycle_set(node, transition, state)
    array = _echo_fault_state()["array"]
    assert array["message"].startswith("stale: inactive"), array
    lifecycle_set(node, "cleanup", "unconfigured")
    assert "Traceback" not in log.read_text()


@pytest.mark.parametrize("exe", EXECUTABLES)
def test_ros2_run_help(exe: str, ros_domain_id: int) -> None:
    out = ros2("run", "skewed_imu_fdi", exe, "--help")
    text = out.stdout
    assert text.strip() and ":class:" not in text and "``" not in text
    assert "CONTRACT.md" not in text and "DESIGN.md" not in text


def test_ros2_pkg_executables_lists_the_user_commands(ros_domain_id: int) -> None:
    out = ros2("pkg", "executables", "skewed_imu_fdi")
    got = sorted(line.split()[1] for line in out.stdout.splitlines())
    assert got == sorted(EXECUTABLES)
