"""The repository builds with colcon, cloned into a workspace's src/, in the ament layout."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PKG = "skewed_imu_fdi"
EXECUTABLES = ("simulate", "replay", "simulator_node", "fdi_node", "record", "plot", "evaluate",
               "campaign", "imu_array_adapter", "fdi_lifecycle_node")
SKIP_PARTS = {".git", ".venv", "build", "install", "log", "__pycache__", ".pytest_cache"}


def repo_files() -> list[Path]:
    """Files a checkout holds: tracked plus untracked-but-not-ignored (git), else a walk."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=REPO_ROOT,
            check=True,
            capture_output=True,
            timeout=20,
        ).stdout
        names = [n for n in out.decode().split("\0") if n]
    except (OSError, subprocess.SubprocessError):
        names = [
            str(p.relative_to(REPO_ROOT))
            for p in REPO_ROOT.rglob("*")
            if p.is_file() and not SKIP_PARTS.intersection(p.relative_to(REPO_ROOT).parts)
        ]
    return [Path(n) for n in names if (REPO_ROOT / n).is_file()]


def clean_env(**extra: str) -> dict[str, str]:
    """This process's environment without any sourced ROS/colcon workspace."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in {"AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "CMAKE_PREFIX_PATH", "PYTHONPATH"}
    }
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.update(extra)
    return env


@pytest.mark.build
def test_colcon_build_in_a_workspace(tmp_path: Path) -> None:
    colcon = shutil.which("colcon") or str(Path(sys.executable).with_name("colcon"))
    assert Path(colcon).exists(), "colcon is not installed beside this python"
    ws = tmp_path / "ws"
    src = ws / "src" / PKG
    for rel in repo_files():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO_ROOT / rel, src / rel)
    assert (src / "package.xml").is_file() and (src / "setup.py").is_file()

    proc = subprocess.run(
        [colcon, "build", "--base-paths", "src", "--event-handlers", "console_direct+"],
        cwd=ws,
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert f"Finished <<< {PKG}" in proc.stdout + proc.stderr

    prefix = ws / "install" / PKG
    for name in EXECUTABLES:
        exe = prefix / "lib" / PKG / name
        assert exe.is_file(), f"{exe} missing"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"
        assert exe.read_text().startswith("#!"), f"{exe} has no shebang"
    assert (prefix / "share" / PKG / "package.xml").is_file()
    configs = sorted(p.relative_to(src) for p in (src / "config").rglob("*.yaml"))
    assert configs, "config/ holds no YAML file"
    layouts = sorted(p.relative_to(src) for p in (src / "config").rglob("*.json"))
    assert Path("config/foxglove/skewed_imu_fdi.json") in layouts  # the Foxglove layout
    for rel in configs + layouts:
        assert (prefix / "share" / PKG / rel).is_file(), f"{rel} not installed"
    # every installed scenario file runs from share/, the recordings it names included
    from skewed_imu_fdi.cli.simulate import load_scenario

    for rel in configs:
        if rel.parts[:2] == ("config", "scenarios"):
            scenario, _ = load_scenario(prefix / "share" / PKG / rel)
            assert scenario.motion.kind != "recording" or scenario.motion.recording is not None
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PKG).is_file()
    for module in ("io/bags.py", "core/engine.py", "tools/campaign.py"):
        assert list(prefix.glob(f"lib/python3*/site-packages/{PKG}/{module}")), module
    assert (ws / "install" / "setup.bash").is_file()

    probe = (
        "from ament_index_python.packages import get_package_prefix; "
        f"print(get_package_prefix({PKG!r}))"
    )
    found = subprocess.run(
        [sys.executable, "-c", probe],
        env=clean_env(AMENT_PREFIX_PATH=str(prefix)),
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    ).stdout.strip()
    assert Path(found) == prefix
    assert all((Path(found) / "lib" / PKG / name).is_file() for name in EXECUTABLES)
