"""The executables run numpy and scipy on one BLAS thread (io/threads.py), unless
OPENBLAS_NUM_THREADS says otherwise; the library leaves a program's BLAS alone."""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PROBE = ("import json, threadpoolctl\n"
         "{setup}\n"
         "import numpy, scipy.linalg\n"
         "print(json.dumps([i['num_threads'] for i in threadpoolctl.threadpool_info()"
         " if i['user_api'] == 'blas']))\n")


def blas_threads(setup: str, **env: str) -> list[int]:
    """The BLAS libraries' thread counts in a fresh process after `setup`."""
    clean = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", PROBE.format(setup=setup)], check=True,
                         capture_output=True, text=True, cwd=REPO, env={**clean, **env},
                         timeout=60)
    return json.loads(out.stdout)


def test_one_blas_thread_limits_numpy_and_scipy() -> None:
    got = blas_threads("from skewed_imu_fdi.io.threads import one_blas_thread\n"
                       "one_blas_thread()")
    assert got and set(got) == {1}, got


def test_the_library_alone_leaves_blas_as_it_was() -> None:
    """Importing the engine changes nothing: the same threads as numpy alone has here
    (one per core this process may use)."""
    assert blas_threads("import skewed_imu_fdi.core.engine") == blas_threads("")


def test_the_environment_is_respected() -> None:
    """With OPENBLAS_NUM_THREADS set, one_blas_thread leaves the threads it gives."""
    baseline = blas_threads("", OPENBLAS_NUM_THREADS="2")
    if max(baseline) < 2:
        pytest.skip("one core for this process: OpenBLAS caps its threads at 1 anyway")
    got = blas_threads("from skewed_imu_fdi.io.threads import one_blas_thread\n"
                       "one_blas_thread()", OPENBLAS_NUM_THREADS="2")
    assert got == baseline, got


#: commands that run no linear algebra: record writes the bytes it receives
NO_BLAS = {"record"}


def _entry_points() -> list[tuple[str, str, str]]:
    text = (REPO / "setup.py").read_text()
    return re.findall(r'"([a-z_]+) = (skewed_imu_fdi\.[a-z_.]+):([a-z_]+)"', text)


@pytest.mark.parametrize("name,module,func", [e for e in _entry_points()
                                              if e[0] not in NO_BLAS])
def test_every_executable_limits_blas_first(name: str, module: str, func: str) -> None:
    """Each installed command's main calls one_blas_thread (a node's through run_node,
    which calls it before rclpy.init)."""
    path = REPO / Path(*module.split(".")).with_suffix(".py")
    fn = next(n for n in ast.walk(ast.parse(path.read_text()))
              if isinstance(n, ast.FunctionDef) and n.name == func)
    called = {c.func.id for c in ast.walk(fn)
              if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)}
    assert called & {"one_blas_thread", "run_node"}, f"{name}: {module}.{func}"


def test_run_node_limits_blas_before_it_starts_rclpy() -> None:
    source = (REPO / "skewed_imu_fdi" / "nodes" / "common.py").read_text()
    body = source[source.index("def run_node("):]
    assert body.index("one_blas_thread()") < body.index("rclpy.init(")


def test_the_entry_points_are_read() -> None:
    names = {n for n, _, _ in _entry_points()}
    assert {"fdi_node", "replay", "evaluate", "simulator_node"} <= names
