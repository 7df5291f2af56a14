"""bench_node (a benchmark, not a test of speed) runs end to end and reports its figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_bench_node_reports_loss_latency_and_cpu(ros_domain_id: int, tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "skewed_imu_fdi.tools.bench_node", "--duration", "1",
         "--rate", "200", "--json", str(out)],
        capture_output=True, text=True, timeout=180,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "latency stamp -> fdi/imu publication (fdi_node's own account): p50" in proc.stdout
    r = json.loads(out.read_text())
    assert r["published"] == 200 and r["sensors"] == 6 and r["compensation"] == "on"
    assert r["taken_by_fdi_node"] + r["lost_to_fdi_node"] == r["published"]
    assert r["fdi_imu_received"] <= r["fdi_imu_published"] <= r["taken_by_fdi_node"]
    lat = r["latency_stamp_to_fdi_imu"]
    assert lat["count"] == r["fdi_imu_received"] and 0 < lat["p50_ms"] <= lat["p99_ms"]
    own, take = r["latency_stamp_to_publish"], r["latency_take_to_publish"]
    assert own["count"] == take["count"] == r["fdi_imu_published"]
    assert r["latency_stamp_to_take"]["count"] == r["taken_by_fdi_node"]
    # the node's take of an epoch comes after its stamp, and its publication before the
    # observer's arrival: percentiles in that order (half a histogram bin of slack)
    assert 0 < take["p50_ms"] <= own["p50_ms"] <= 1.05 * lat["p50_ms"]
    assert 0 < r["fdi_node_cpu_share"] < 2 and 0.0 <= r["steal_share"] < 1.0
    assert "stolen by the hypervisor" in proc.stdout


def test_steal_share_from_proc_stat() -> None:
    from skewed_imu_fdi.tools.bench_node import machine_ticks, steal_share

    total, stolen = machine_ticks()
    assert total > 0 and 0 <= stolen <= total
    assert steal_share((total, stolen), (total, stolen)) == 0.0  # no time passed
    assert steal_share((1000, 10), (1400, 110)) == 0.25
