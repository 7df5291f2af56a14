"""Honest dependencies: every third-party module the package imports is declared in
package.xml with a rosdep key that resolves (ros/rosdistro's, or rosdep/skewed_imu_fdi.yaml's),
and pinned in requirements.txt; every executable the README names is installed."""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "skewed_imu_fdi"

#: import name -> (rosdep key, PyPI name in requirements.txt or None for a ROS package)
KEYS = {
    "numpy": ("python3-numpy", "numpy"),
    "scipy": ("python3-scipy", "scipy"),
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
#: keys of ros/rosdistro's rosdep/python.yaml (read 2026-12-21: apt packages on Ubuntu)
ROSDISTRO_PYTHON_KEYS = {"python3-numpy", "python3-scipy", "python3-yaml",
                         "python3-matplotlib", "python3-tqdm", "python3-pytest",
                         "python3-hypothesis"}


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


def declared(kind: str) -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()
    return {e.text.strip() for e in root.iter(kind) if e.text}


def test_every_third_party_import_is_declared_in_package_xml() -> None:
    modules = imports()
    unknown = modules - set(KEYS)
    assert not unknown, f"imported but not mapped to a rosdep key here: {sorted(unknown)}"
    missing = {KEYS[m][0] for m in modules} - declared("exec_depend")
    assert not missing, f"imported but not an exec_depend of package.xml: {sorted(missing)}"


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
