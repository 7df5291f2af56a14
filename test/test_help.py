"""Every installed executable answers --help with exit status 0 and a description that is
whole (not its docstring's first line cut mid-sentence); the nodes list their parameters
instead of failing on a missing one."""

from __future__ import annotations

import os
import re
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from skewed_imu_fdi.core.config import FDI_PARAMETERS, SHARED_PARAMETERS
from skewed_imu_fdi.nodes.specs import (
    FDI_NODE_PARAMETERS,
    IMU_ARRAY_PARAMETERS,
    SIMULATOR_NODE_PARAMETERS,
)
from skewed_imu_fdi.sim.scenario import SCENARIO_PARAMETERS
from skewed_imu_fdi.tools.live_demo import executable

SCRIPTS = sorted(set(re.findall(r'"([a-z_]+) = skewed_imu_fdi\.',
                                (Path(__file__).resolve().parents[1] / "setup.py").read_text())))
NODES = {
    "fdi_node": SHARED_PARAMETERS + FDI_PARAMETERS + FDI_NODE_PARAMETERS,
    "fdi_lifecycle_node": SHARED_PARAMETERS + FDI_PARAMETERS + FDI_NODE_PARAMETERS,
    "simulator_node": SHARED_PARAMETERS + SCENARIO_PARAMETERS + SIMULATOR_NODE_PARAMETERS,
    "imu_array_adapter": IMU_ARRAY_PARAMETERS,
}


@pytest.fixture(scope="module")
def helps() -> dict[str, subprocess.CompletedProcess]:
    import domain_coordinator

    with domain_coordinator.domain_id() as domain:
        # DDS kept on loopback in a domain of this module's own, were anything to start it
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
               "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

        def run(name: str) -> subprocess.CompletedProcess:
            return subprocess.run([str(executable(name)), "--help"], env=env,
                                  capture_output=True, text=True, timeout=120)
        with ThreadPoolExecutor(max_workers=2) as pool:
            return dict(zip(SCRIPTS, pool.map(run, SCRIPTS), strict=True))


@pytest.mark.parametrize("name", SCRIPTS)
def test_help_is_whole(helps: dict[str, subprocess.CompletedProcess], name: str) -> None:
    proc = helps[name]
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "error" not in proc.stderr.lower()
    if name in NODES:
        for spec in NODES[name]:
            assert f"  {spec.name} ({spec.type}," in text, spec.name
        return
    # argparse: the description is the paragraph after the usage lines
    description = text.split("\n\n")[1]
    assert description.startswith(f"{name}:"), description
    assert description.rstrip()[-1] in ".:)", f"cut mid-sentence: {description!r}"


@pytest.mark.parametrize("name", SCRIPTS)
def test_help_is_plain_text(helps: dict[str, subprocess.CompletedProcess], name: str) -> None:
    """No Sphinx markup and no pointer to a file the package does not install."""
    text = helps[name].stdout
    assert not re.search(r":[a-z]+:`|``", text), name
    assert "CONTRACT.md" not in text and "DESIGN.md" not in text, name
