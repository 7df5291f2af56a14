"""Honest dependencies: every third-party module the installed commands import is an
exec_depend of package.xml, and nothing else is (the developer harnesses' and the tests'
are test_depends, an optional one is imported under ``except ImportError``); every key
resolves (ros/rosdistro's, or rosdep/skewed_imu_fdi.yaml's) and is pinned in
requirements.txt; every executable the README names is installed."""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "skewed_imu_fdi"

#: import name -> (rosdep key, PyPI name in requirements.txt or None for a ROS package)
KEYS = {
    "numpy": ("python3-numpy", "numpy"),
    "scipy": ("python3-scipy", "scipy"),
    "threadpoolctl": ("python3-threadpoolctl", "threadpoolctl"),
    "yaml": ("python3-yaml", "pyyaml"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "tqdm": ("python3-tqdm", "tqdm"),
    "rosbags": ("python3-rosbags-pip", "rosbags"),
    "mcap": ("python3-mcap-pip", "mcap"),
    "distributed": ("python3-distributed", "distributed"),
    "rclpy": ("rclpy", None),
    "rcl_interfaces": ("rcl_interfaces", None),
    "sensor_msgs": ("sensor_msgs", None),
    "diagnostic_msgs": ("diagnostic_msgs", None),
    "ament_index_python": ("ament_index_python", None),
    "domain_coordinator": ("domain_coordinator", None),
    "lifecycle_msgs": ("lifecycle_msgs", None),
    "pytest": ("python3-pytest", "pytest"),
    "hypothesis": ("python3-hypothesis", "hypothesis"),
}
#: the tests' own modules (test/, and one test_dask writes for itself), not dependencies
TEST_MODULES = {p.stem for p in (REPO / "test").glob("*.py")} | {"only_here_skewed"}
#: keys of ros/rosdistro's rosdep/python.yaml (read 2026-12-21: apt packages on Ubuntu,
#: python3-rosbags-pip a pip rule)
ROSDISTRO_PYTHON_KEYS = {"python3-numpy", "python3-scipy", "python3-yaml",
                         "python3-matplotlib", "python3-tqdm", "python3-pytest",
                         "python3-hypothesis", "python3-rosbags-pip"}


def imports(folder: Path = PACKAGE) -> set[str]:
    """The top-level modules a folder's code imports, standard library and the package
    aside."""
    found: set[str] = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {"skewed_imu_fdi"}


def _optional(tree: ast.AST) -> set[int]:
    """The ids of the import nodes inside a ``try`` that catches ImportError."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try) and any(
                isinstance(h.type, ast.Name) and h.type.id in ("ImportError",
                                                                "ModuleNotFoundError")
                for h in node.handlers):
            for stmt in node.body:
                out |= {id(n) for n in ast.walk(stmt)
                        if isinstance(n, ast.Import | ast.ImportFrom)}
    return out


def module_imports(path: Path) -> tuple[set[str], set[str], set[str]]:
    """A module's (package modules, third-party modules, optional third-party modules)."""
    name = ".".join(path.relative_to(REPO).with_suffix("").parts)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    package = package.removesuffix(".__init__")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    optional = _optional(tree)
    own: set[str] = set()
    third: set[str] = set()
    maybe: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            tops = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                target = f"{base}.{node.module}" if node.module else base
                own |= {target} | {f"{target}.{a.name}" for a in node.names}
                continue
            tops = [node.module or ""]
            if tops[0].startswith("skewed_imu_fdi"):
                own |= {tops[0]} | {f"{tops[0]}.{a.name}" for a in node.names}
                continue
        else:
            continue
        for t in tops:
            if t.startswith("skewed_imu_fdi"):
                own.add(t)
            elif t.split(".")[0] not in sys.stdlib_module_names:
                (maybe if id(node) in optional else third).add(t.split(".")[0])
    return own, third, maybe


def _file(module: str) -> Path | None:
    base = REPO.joinpath(*module.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def entry_points() -> set[str]:
    return set(re.findall(r'"[a-z_]+ = (skewed_imu_fdi[\w.]*):\w+"',
                          (REPO / "setup.py").read_text()))


def runtime_imports() -> tuple[set[str], set[str]]:
    """The third-party modules the installed commands' code reaches (their import
    closure within the package), required and optional."""
    todo, seen = list(entry_points()), set()
    required: set[str] = set()
    optional: set[str] = set()
    while todo:
        module = todo.pop()
        path = _file(module)
        if path is None or path in seen:
            continue
        seen.add(path)
        own, third, maybe = module_imports(path)
        required |= third
        optional |= maybe
        parts = module.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]  # its packages
        todo += sorted(own)
    return required, optional - required


def declared(kind: str) -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()
    return {e.text.strip() for e in root.iter(kind) if e.text}


def test_every_third_party_import_is_declared_in_package_xml() -> None:
    modules = imports()
    unknown = modules - set(KEYS)
    assert not unknown, f"imported but not mapped to a rosdep key here: {sorted(unknown)}"
    missing = {KEYS[m][0] for m in modules} - declared("exec_depend") - declared("test_depend")
    assert not missing, f"imported but not declared in package.xml: {sorted(missing)}"


def test_the_runtime_depends_are_what_the_installed_commands_import() -> None:
    required, optional = runtime_imports()
    assert {"rclpy", "numpy", "rosbags"} <= required  # (the closure reaches the nodes)
    runtime = {KEYS[m][0] for m in required}
    assert runtime == declared("exec_depend"), (
        f"exec_depends not imported at run time: {sorted(declared('exec_depend') - runtime)}; "
        f"imported but not exec_depends: {sorted(runtime - declared('exec_depend'))}")
    # Dask only behind evaluate/campaign --scheduler: `rosdep install` of the package
    # alone does not bring it, and the import says how to get it
    assert "distributed" in optional and "python3-distributed" not in declared("exec_depend")
    assert "domain_coordinator" not in required | optional


def test_a_missing_dask_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    from skewed_imu_fdi.tools import montecarlo

    real = builtins.__import__

    def no_dask(name: str, *args: object, **kwargs: object) -> object:
        if name.split(".")[0] == "distributed":
            raise ImportError(f"No module named {name!r}")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(montecarlo.SchedulerError, match="pip install distributed"):
        montecarlo.connect("tcp://127.0.0.1:8786")


def test_every_third_party_import_of_the_tests_is_a_dependency() -> None:
    """What the tests import beyond the package's own dependencies is a test_depend
    (lifecycle_msgs, pytest, hypothesis)."""
    modules = imports(REPO / "test") - TEST_MODULES
    unknown = modules - set(KEYS)
    assert not unknown, f"imported by the tests but not mapped here: {sorted(unknown)}"
    missing = {KEYS[m][0] for m in modules} - declared("exec_depend") - declared("test_depend")
    assert not missing, f"imported by the tests but not declared: {sorted(missing)}"


def test_every_key_resolves() -> None:
    custom = yaml.safe_load((REPO / "rosdep" / "skewed_imu_fdi.yaml").read_text())
    ros_packages = {k for k, pypi in KEYS.values() if pypi is None}
    for key in declared("exec_depend") | declared("test_depend"):
        if key in ros_packages or key in ROSDISTRO_PYTHON_KEYS:
            continue
        assert key in custom, f"{key}: neither a ros/rosdistro key nor in rosdep/"
        rule = custom[key]["ubuntu"]
        pip = rule.get("pip", {}).get("packages") if isinstance(rule, dict) else None
        assert pip or isinstance(rule, list), (key, rule)
        if key.endswith("-pip"):
            assert pip, f"{key} is named -pip but installs no pip package"


def test_every_python_dependency_is_pinned_in_requirements() -> None:
    pinned = {re.split(r"[\[=<>]", line)[0].strip().lower()
              for line in (REPO / "requirements.txt").read_text().splitlines()
              if line.strip() and not line.startswith("#")}
    for module in imports():
        pypi = KEYS[module][1]
        if pypi is not None:
            assert pypi in pinned, f"{module} ({pypi}) is not in requirements.txt"


def test_every_executable_the_readme_names_is_a_console_script() -> None:
    readme = (REPO / "README.md").read_text()
    section = readme.split("## Executables", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"^\| `([a-z_]+)` \|", section, re.M))
    named |= set(re.findall(r"ros2 run skewed_imu_fdi ([a-z_]+)", readme))
    scripts = set(re.findall(r'"([a-z_]+) = skewed_imu_fdi\.', (REPO / "setup.py").read_text()))
    assert named and not named - scripts, sorted(named - scripts)
