"""The benchmark script runs and reports its figures (a smoke test; the figures are not checked)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_bench_prints_and_writes_its_figures(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.cli.bench", "--epochs", "150", "--repeat", "1",
         "--sizes", "6,12", "--json", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "command: python -m skewed_imu_fdi.cli.bench --epochs 150" in proc.stdout
    assert "machine: " in proc.stdout and "Python " in proc.stdout
    data = json.loads(out.read_text())
    assert data["machine"]["affinity"] is None or len(data["machine"]["affinity"]) == 1
    rows = data["results"]
    assert [(r["n"], r["compensation"]) for r in rows] == [(6, False), (12, False), (6, True),
                                                           (12, True)]
    for row in rows:
        assert row["epochs"] == 150
        assert set(row["epochs_per_s"]) == {"engine", "replay", "replay_output"}
        assert all(v > 0 for v in row["epochs_per_s"].values())
        comp = "on" if row["compensation"] else "off"
        assert f"{row['n']:>3} {comp:>12} {150:>7}" in proc.stdout


def test_bench_rejects_bad_options() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.cli.bench", "--sizes", "3"],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )
    assert proc.returncode == 2 and "sizes at least 4" in proc.stderr
