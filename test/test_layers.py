"""The package's imports point one way (issue 12; README, "Layout"):

    tools -> cli -> nodes -> outputs -> sim -> io -> core -> topics

A module imports from its own layer or the ones below, never above; there is no cycle
between modules; the core imports numpy, scipy and the standard library only; rclpy is
imported by the ROS layer (nodes) and by the harnesses that start nodes (tools) alone; and
nothing but tools imports tools. Read from the source with ast, so a wrong-way import
inside a function counts too.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "skewed_imu_fdi"
LAYERS = ["topics", "core", "io", "sim", "outputs", "nodes", "cli", "tools"]
CORE_THIRD_PARTY = {"numpy", "scipy"}
ROS = {"rclpy", "rosidl_runtime_py", "sensor_msgs", "diagnostic_msgs", "std_msgs",
       "builtin_interfaces", "geometry_msgs", "ament_index_python"}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None  # the package's own __init__: no layer


def imports(path: Path) -> tuple[set[str], set[str]]:
    """(modules of the package, top-level names of everything else) that `path` imports."""
    module = module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    inner: set[str] = set()
    outer: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                (inner if alias.name.startswith("skewed_imu_fdi") else outer).add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("skewed_imu_fdi"):
                outer.add(target)
                continue
            for alias in node.names:  # `from . import x` may name a module
                sub = f"{target}.{alias.name}"
                inner.add(sub if _is_module(sub) else target)
    return {m for m in inner if m != module}, {m.split(".")[0] for m in outer}


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (PACKAGE.parent / rel).with_suffix(".py").is_file() or \
        (PACKAGE.parent / rel / "__init__.py").is_file()


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
GRAPH = {m: imports(p) for m, p in MODULES.items()}


def test_every_module_is_in_a_layer() -> None:
    assert {layer(m) for m in MODULES} - {None} <= set(LAYERS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module: str) -> None:
    here = layer(module)
    if here is None:
        return
    for dep in sorted(GRAPH[module][0]):
        there = layer(dep)
        assert there is not None, f"{module} imports the package's __init__"
        assert LAYERS.index(there) <= LAYERS.index(here), \
            f"{module} ({here}) imports {dep} ({there}), a layer above it"
        if there == "tools":
            assert here == "tools", f"{module} imports the harness {dep}"


def test_no_import_cycle() -> None:
    edges = {m: {d for d in deps if d in MODULES} for m, (deps, _) in GRAPH.items()}
    state: dict[str, int] = defaultdict(int)  # 0 new, 1 on the stack, 2 done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(edges[m]):
            if state[d] == 1:
                cycle = path[path.index(d):] + [d] if d in path else [m, d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if state[d] == 0:
                visit(d, [*path, d])
        state[m] = 2

    for m in sorted(edges):
        if state[m] == 0:
            visit(m, [m])


def test_the_core_is_numpy_and_scipy_only() -> None:
    for module, (_inner, outer) in GRAPH.items():
        if layer(module) in ("core", "topics"):
            foreign = outer - CORE_THIRD_PARTY - set(sys.stdlib_module_names) - {"__future__"}
            assert not foreign, f"{module} imports {sorted(foreign)}"


def test_rclpy_only_in_the_ros_layer_and_the_harnesses() -> None:
    for module, (_inner, outer) in GRAPH.items():
        if outer & ROS:
            assert layer(module) in ("nodes", "tools"), f"{module} imports {sorted(outer & ROS)}"


def test_the_checks_above_can_fail() -> None:
    """The reader sees relative imports inside functions and `from . import module`."""
    source = MODULES["skewed_imu_fdi.sim.scenario"].read_text()
    assert "        from ..io.bags import" in source  # an import inside a function ...
    assert "skewed_imu_fdi.io.bags" in GRAPH["skewed_imu_fdi.sim.scenario"][0]  # ... is seen
    assert "skewed_imu_fdi.tools.field" in GRAPH["skewed_imu_fdi.tools.campaign"][0]
    assert "rclpy" in GRAPH["skewed_imu_fdi.nodes.fdi_node"][1]


MAX_FUNCTION_LINES = 80


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_function_is_longer_than_80_lines(module: str) -> None:
    """Long functions hide stages that deserve a name (issue 12)."""
    tree = ast.parse(MODULES[module].read_text())
    long = [f"{node.name} ({node.end_lineno - node.lineno + 1} lines, line {node.lineno})"
            for node in ast.walk(tree)
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, f"{module}: {', '.join(long)}"
