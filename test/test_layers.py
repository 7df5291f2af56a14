"""The package's imports point one way (docs/architecture.md):

    tools -> cli -> nodes -> outputs -> sim -> io -> core -> topics

A module imports from its own layer or the ones below, never above; there is no cycle
between modules (an import for type annotations only, under ``if TYPE_CHECKING:``, never
runs and is left out of that check, not out of the layers'); the core imports numpy, scipy
and the standard library only; rclpy is imported by the ROS layer (nodes) and by the
harnesses that start nodes (tools) alone; and nothing but tools imports tools. Read from
the source with ast, so a wrong-way import inside a function counts too. And the sizes stay
small: no function over 80 lines, no class over 400 lines or 20 instance attributes, no
module over 600 lines.
"""

from __future__ import annotations

import ast
import re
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


def _type_checking_only(tree: ast.Module) -> set[int]:
    """The ids of the import nodes under ``if TYPE_CHECKING:``."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and \
                node.test.id == "TYPE_CHECKING":
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def imports(path: Path, runtime: bool = False, source: str | None = None
            ) -> tuple[set[str], set[str]]:
    """(modules of the package, top-level names of everything else) that `path` imports
    (its text, or `source` as if it were there); with `runtime`, without the imports for
    type checking only."""
    module = module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    inner: set[str] = set()
    outer: set[str] = set()
    tree = ast.parse(path.read_text() if source is None else source)
    skip = _type_checking_only(tree) if runtime else set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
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
RUNTIME = {m: imports(p, runtime=True)[0] for m, p in MODULES.items()}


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
    edges = {m: {d for d in deps if d in MODULES} for m, deps in RUNTIME.items()}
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


def test_the_import_reader_sees_every_kind_of_import() -> None:
    """Relative imports inside functions, `from . import module`, and type-only imports
    (in the layers' graph, not in the runtime one), read as a module of core would be."""
    probe = PACKAGE / "core" / "_probe_imports.py"  # (read as text, never written)
    source = ("from __future__ import annotations\n"
              "from typing import TYPE_CHECKING\n"
              "from . import geometry\n"
              "if TYPE_CHECKING:\n    from .engine import FdiEngine\n"
              "def f():\n    from ..io.bags import open_bag\n    import rclpy\n")
    inner, outer = imports(probe, source=source)
    runtime = imports(probe, runtime=True, source=source)[0]
    assert {"skewed_imu_fdi.core.geometry", "skewed_imu_fdi.core.engine",
            "skewed_imu_fdi.io.bags"} <= inner
    assert "rclpy" in outer
    assert "skewed_imu_fdi.core.engine" not in runtime
    assert "skewed_imu_fdi.io.bags" in runtime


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


MAX_CLASS_LINES = 400
MAX_ATTRIBUTES = 20
MAX_MODULE_LINES = 600
#: what is still over the caps, at its size now (lines, instance attributes), until it is
#: split: it may shrink, not grow, and once within the caps it leaves this list
OVER_THE_CAPS: dict[str, tuple[int, int]] = {
}


def instance_attributes(cls: ast.ClassDef) -> set[str]:
    """Every `self.x = …` in the class' methods, its __slots__ and its annotated fields
    (a dataclass' or a NamedTuple's)."""
    names = {n.attr for n in ast.walk(cls) if isinstance(n, ast.Attribute)
             and isinstance(n.ctx, ast.Store) and isinstance(n.value, ast.Name)
             and n.value.id == "self"}
    for stmt in cls.body:
        if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name) and \
                not (isinstance(stmt.annotation, ast.Name) and stmt.annotation.id == "ClassVar"):
            names.add(stmt.target.id)
        elif isinstance(stmt, ast.Assign) and any(isinstance(t, ast.Name) and
                                                  t.id == "__slots__" for t in stmt.targets):
            names |= set(ast.literal_eval(stmt.value))
    return names


def sizes() -> dict[str, tuple[int, int]]:
    """Per module and per class (qualified name): (lines, instance attributes)."""
    out: dict[str, tuple[int, int]] = {}
    for module, path in MODULES.items():
        source = path.read_text()
        out[module] = (source.count("\n"), 0)
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.ClassDef):
                out[f"{module}.{node.name}"] = (node.end_lineno - node.lineno + 1,
                                                len(instance_attributes(node)))
    return out


SIZES = sizes()


def over_the_caps(name: str) -> list[str]:
    lines, attributes = SIZES[name]
    cap = MAX_MODULE_LINES if name in MODULES else MAX_CLASS_LINES
    found = []
    if lines > cap:
        found.append(f"{lines} lines (at most {cap})")
    if attributes > MAX_ATTRIBUTES:
        found.append(f"{attributes} instance attributes (at most {MAX_ATTRIBUTES})")
    return found


@pytest.mark.parametrize("name", sorted(SIZES))
def test_classes_and_modules_stay_small(name: str) -> None:
    found = over_the_caps(name)
    if name in OVER_THE_CAPS:
        assert found, f"{name} is within the caps now: take it off OVER_THE_CAPS"
        (lines, attributes), (most_lines, most_attributes) = SIZES[name], OVER_THE_CAPS[name]
        assert lines <= most_lines and attributes <= most_attributes, \
            f"{name} grew: {', '.join(found)}"
    else:
        assert not found, f"{name}: {', '.join(found)}"


def test_the_size_checks_can_fail() -> None:
    tree = ast.parse("class A:\n    __slots__ = ('a', 'b')\n    c: int\n"
                     "    def f(self):\n        self.d = self.a\n")
    assert instance_attributes(tree.body[0]) == {"a", "b", "c", "d"}
    assert set(OVER_THE_CAPS) <= set(SIZES)
    assert SIZES["skewed_imu_fdi.core.engine.FdiEngine"][1] > 10


#: what the engine once answered beside its StepResult: per-epoch results read off its
#: attributes, and the outputs driving its deferred filter update
PER_EPOCH_SIDE_CHANNELS = re.compile(
    r"\b(last_statistics|last_snapshot_statistics|last_dfi|last_decision|last_look|"
    r"window_widening|_statistics_bank)\b|engine\.complete\(")


@pytest.mark.parametrize("module", sorted(m for m in MODULES if layer(m) in
                                          ("cli", "outputs", "tools", "nodes", "core")))
def test_per_epoch_results_leave_the_engine_only_in_its_step_result(module: str) -> None:
    """The StepResult (and a block's QuietRun) is the only channel of a per-epoch result;
    the engine runs its own deferred filter update."""
    found = sorted({m.group(0) for m in
                    PER_EPOCH_SIDE_CHANNELS.finditer(MODULES[module].read_text())})
    assert not found, f"{module} uses {found}"


def test_the_side_channel_check_can_fail() -> None:
    assert PER_EPOCH_SIDE_CHANNELS.search("x = engine.last_statistics[0]")
    assert PER_EPOCH_SIDE_CHANNELS.search("    engine.complete()")
    assert not PER_EPOCH_SIDE_CHANNELS.search("res.statistics")
