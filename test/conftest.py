"""Shared test set-up: DDS stays on loopback, each ROS test gets its own domain."""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Iterator
from pathlib import Path

# One arithmetic on every x86-64 machine, for the golden outputs (test_golden.py): numpy and
# OpenBLAS pick their kernels by the CPU they find, and AVX-512 ones round the last bits
# differently from AVX2 ones. Both read these at import, so they are set before numpy is.
if platform.machine() in ("x86_64", "AMD64"):
    if "numpy" in sys.modules:
        raise RuntimeError("numpy was imported before test/conftest.py could pin its kernels")
    os.environ["OPENBLAS_CORETYPE"] = "Haswell"
    os.environ["NPY_DISABLE_CPU_FEATURES"] = "X86_V4 AVX512_ICL AVX512_SPR"

import pytest  # noqa: E402

# Forced, not defaulted: no test may let DDS discovery leave this machine.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

REPO_ROOT = Path(__file__).resolve().parents[1]


def find_shared_dir() -> Path | None:
    """The project's shared/ folder: ``../shared`` beside the repository, else
    ``$SKEWED_IMU_FDI_SHARED``."""
    candidates = [REPO_ROOT.parent / "shared"]
    env = os.environ.get("SKEWED_IMU_FDI_SHARED")
    if env:
        candidates.append(Path(env))
    for cand in candidates:
        if (cand / "real_bags").is_dir():
            return cand.resolve()
    return None


#: bags recorded by other people's tools, copied into the repository (bags/real/PROVENANCE.md)
REAL_BAGS = REPO_ROOT / "bags" / "real"


@pytest.fixture(scope="session")
def real_bags() -> Path:
    """The real bags of bags/real: a clone runs every test without ../shared."""
    assert (REAL_BAGS / "PROVENANCE.md").is_file(), f"{REAL_BAGS} is missing"
    return REAL_BAGS


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    found = find_shared_dir()
    if found is None and os.environ.get("CI"):
        pytest.fail(f"CI must have the shared/ folder at {REPO_ROOT.parent / 'shared'}")
    if found is None:
        pytest.skip(
            f"shared/ folder not found at {REPO_ROOT.parent / 'shared'} "
            "and SKEWED_IMU_FDI_SHARED is not set"
        )
    return found


@pytest.fixture
def ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS_DOMAIN_ID reserved for this test (domain_coordinator), set in os.environ."""
    import domain_coordinator

    with domain_coordinator.domain_id() as domain:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        yield domain


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "build: runs colcon build in a scratch workspace (bounded to about 60 s)"
    )
