"""soak (a benchmark, not a test of memory) runs end to end and reports its figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_soak_reports_memory_loss_and_latency(ros_domain_id: int, tmp_path: Path) -> None:
    out = tmp_path / "soak.json"
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.tools.soak", "--minutes", "0.1", "--rate", "200",
         "--warmup", "1", "--sample-every", "1", "--json", str(out)],
        capture_output=True, text=True, timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "resident memory (VmRSS):" in proc.stdout
    r = json.loads(out.read_text())
    assert r["published"] == 1200 and r["sensors"] == 6 and r["compensation"] == "on"
    assert r["taken_by_fdi_node"] + r["lost_to_fdi_node"] == r["published"]
    assert 10_000 < r["rss_start_kib"] <= r["rss_max_kib"]
    assert r["rss_growth_mb"] == (r["rss_end_kib"] - r["rss_start_kib"]) / 1024
    assert r["growth_ok"] == (r["rss_growth_mb"] < 5.0)
    assert len(r["rss_samples"]) >= 3 and r["rss_samples"][-1][1] == r["rss_end_kib"]
    lat = r["latency_stamp_to_fdi_imu"]
    assert lat["count"] == r["fdi_imu_received"] and 0 < lat["p50_ms"] <= lat["p99_ms"]
    own = r["latency_stamp_to_publish"]
    assert own["count"] == r["fdi_imu_published"] and 0 < own["p50_ms"] <= own["p99_ms"]
    assert r["latency_stamp_to_take"]["count"] == r["taken_by_fdi_node"]
    assert 0 < r["latency_take_to_publish"]["p50_ms"] <= own["p50_ms"]
    assert "the input's share, stamp -> fdi_node's take: p50" in proc.stdout


def test_soak_rejects_bad_options() -> None:
    proc = subprocess.run([sys.executable, "-m", "skewed_imu_fdi.tools.soak", "--minutes", "0.1",
                           "--warmup", "6"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--warmup must be shorter than the run" in proc.stderr
