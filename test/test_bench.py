"""The benchmark script runs and reports its figures (a smoke test; the figures are not checked)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_bench_prints_and_writes_its_figures(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.tools.bench", "--epochs", "150", "--repeat", "1",
         "--sizes", "6,12", "--detectors", "mvt,glr", "--json", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "command: python -m skewed_imu_fdi.tools.bench --epochs 150" in proc.stdout
    assert "machine: " in proc.stdout and "Python " in proc.stdout
    data = json.loads(out.read_text())
    assert data["machine"]["affinity"] is None or len(data["machine"]["affinity"]) == 1
    rows = data["results"]
    assert [(r["n"], r["compensation"], r["detector"]) for r in rows] == [
        (n, comp, det) for comp in (False, True) for n in (6, 12) for det in ("mvt", "glr")]
    for row in rows:
        assert row["epochs"] == 150
        assert set(row["epochs_per_s"]) == {"engine", "engine_blocks", "replay_per_epoch",
                                            "replay", "replay_output", "rosbags"}
        assert all(v > 0 for v in row["epochs_per_s"].values())
        comp = "on" if row["compensation"] else "off"
        assert f"{row['n']:>3} {comp:>12} {row['detector']:>8} {150:>7}" in proc.stdout


def test_bench_rejects_bad_options() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.tools.bench", "--sizes", "3"],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )
    assert proc.returncode == 2 and "sizes at least 4" in proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.tools.bench", "--detectors", "mvt,cusum"],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )
    assert proc.returncode == 2 and "--detectors: a list of mvt, glt and glr" in proc.stderr


def test_bench_scale_table_counts_hypotheses_and_parity_rows(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.tools.bench", "--epochs", "60", "--repeat", "1",
         "--sizes", "6", "--compensation", "off", "--scale", "--scale-epochs", "80",
         "--json", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert [(r["n"], r["compensation"]) for r in data["results"]] == [(6, False)]
    sizes = [4, 6, 8, 12, 16]
    rows = data["scale"]
    assert [(r["n"], r["compensation"]) for r in rows] == \
        [(n, False) for n in sizes] + [(n, True) for n in sizes]
    for r in rows:
        n = r["n"]
        pairs = n * (n - 1) // 2 if n >= 5 else 0  # a pair needs 3 sensors left + 1 relation
        assert r["hypotheses"] == 1 + n + pairs
        assert r["parity_rows"] == (n - 3) + n * (n - 4) + pairs * (n - 5)
        assert r["epochs"] == 80 and r["epochs_per_s"] > 0
        assert r["real_time_1khz"] == (r["epochs_per_s"] >= 1000)
    lines = proc.stdout.splitlines()
    head = lines.index(next(x for x in lines if "hypotheses" in x and "parity rows" in x))
    assert [int(x.split()[0]) for x in lines[head + 2 : head + 2 + len(sizes)]] == sizes
    assert lines[head + 2].split()[1:3] == ["5", "1"]  # n = 4: detection + 4 singles, 1 row


def test_bench_default_output_has_no_scale_table(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.tools.bench", "--epochs", "60", "--repeat", "1",
         "--sizes", "6", "--compensation", "off"],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "hypotheses" not in proc.stdout and "replay --output" in proc.stdout


def test_bench_ab_times_both_trees_alternately(capsys: pytest.CaptureFixture[str]) -> None:
    """bench_ab against HEAD itself (a worktree of this checkout): a line per run and tree,
    then the best and median of each, and the worktree is gone afterwards."""
    from skewed_imu_fdi.tools import bench_ab

    repo = bench_ab.REPO
    if subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"],
                      capture_output=True).returncode:
        pytest.skip("not a git checkout")
    before = subprocess.run(["git", "-C", str(repo), "worktree", "list"], capture_output=True,
                            text=True, check=True).stdout
    assert bench_ab.main(["--base", "HEAD", "--runs", "2", "--repeat", "1",
                          "--epochs", "200"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in out[:4]] == ["run 1 base", "run 1 this",
                                                        "run 2 base", "run 2 this"]
    assert out[4].startswith("n = 6 MVT without compensation: best ") and " %)" in out[4]
    assert out[5].startswith("n = 6 MVT with compensation: best ")
    assert bench_ab.main(["--base", "HEAD", "--runs", "1", "--repeat", "1", "--epochs", "100",
                          "--cases", "5:on:glr,5:filter"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "5:on:glr" in out[0] and "5:filter" in out[0]
    assert out[2].startswith("n = 5 GLR with compensation: best ")
    assert out[3].startswith("n = 5 compensation filter alone (steps/s): best ")
    after = subprocess.run(["git", "-C", str(repo), "worktree", "list"], capture_output=True,
                           text=True, check=True).stdout
    assert after == before


def test_bench_ab_times_the_tree_it_is_given(tmp_path: Path) -> None:
    """The child imports the package from the tree it times, not from the working
    directory; a tree whose package resolves elsewhere is refused."""
    from skewed_imu_fdi.tools import bench_ab

    copy = tmp_path / "copy"
    shutil.copytree(REPO / "skewed_imu_fdi", copy / "skewed_imu_fdi",
                    ignore=shutil.ignore_patterns("__pycache__"))
    got = bench_ab.time_tree(copy, 50, 1, [(6, "off", "mvt")])
    assert list(got) == ["6:off:mvt"] and got["6:off:mvt"] > 0
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "skewed_imu_fdi").symlink_to(REPO / "skewed_imu_fdi")
    with pytest.raises(RuntimeError, match="not the tree"):
        bench_ab.time_tree(linked, 50, 1, [(6, "off", "mvt")])


@pytest.mark.parametrize("cases", ["6:on", "3:on:mvt", "6:maybe:mvt", "6:on:cusum", "",
                                   "6:filter:x"])
def test_bench_ab_refuses_a_case_it_cannot_run(cases: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from skewed_imu_fdi.tools import bench_ab

    with pytest.raises(SystemExit) as exc:
        bench_ab.main(["--base", "HEAD", "--cases", cases])
    assert exc.value.code == 2
    assert "--cases: " in capsys.readouterr().err


def test_bench_replay_prints_and_writes_its_figures(tmp_path: Path) -> None:
    out = tmp_path / "bench_replay.json"
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.tools.bench_replay", "--duration", "2",
         "--repeat", "1", "--json", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "command: python -m skewed_imu_fdi.tools.bench_replay --duration 2" in proc.stdout
    rows = json.loads(out.read_text())["rows"]
    assert [r["compensation"] for r in rows] == ["off", "on"]
    for row in rows:
        assert row["epochs"] == 400
        assert set(row["epochs_per_s"]) == {"replay", "replay_per_epoch", "replay_output",
                                            "rosbags"}
        assert all(v > 0 for v in row["epochs_per_s"].values())
        assert f"compensation {row['compensation']}: 400 epochs" in proc.stdout


def test_bench_blas_runs_each_mode_with_its_thread_count() -> None:
    """The default run has OpenBLAS's own threads (one per core), the other one."""
    from skewed_imu_fdi.tools import bench_blas

    default, one = bench_blas.run("default", 6, 20), bench_blas.run("one", 6, 20)
    assert set(one["threads"]) == {1} and one["epochs"] == 19
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert max(default["threads"]) > 1 or (cores or 1) == 1
    assert default["wall"] > 0 and one["cpu"] > 0
