"""The compensation report runs and says what compensation buys (short runs)."""

from __future__ import annotations

from pathlib import Path

from skewed_imu_fdi.tools.compensation_report import run_case, table

REPO = Path(__file__).resolve().parents[1]


def test_report_rows_for_the_paper_cone() -> None:
    path = str(REPO / "config" / "scenarios" / "paper_cone5.yaml")
    rows = [run_case(path, comp, healthy, 0.25) for comp in ("auto", "off", "off_widened")
            for healthy in (True, False)]
    on_h, on_f, off_h, off_f, wide_h, wide_f = rows
    assert on_h["calibrated"] is not None and on_h["calibrated"] < 2.0
    assert on_h["alarms"] == 0 and on_h["wrongly_excluded"] == []
    assert on_f["excluded"] == ["gyro_1"] and 0 <= on_f["isolation_delay"] <= 0.1
    # the errors look like faults: alarms (and a misaligned gyro may be blamed for its own
    # error: unmodelled, it is a fault to the tests; what compensation and widening are for)
    assert off_h["alarms"] > 0
    assert off_h["exceed_share"] > 0.5
    # widened by its priors, the uncompensated test blames nobody and still sees a fault
    assert wide_h["alarms"] == 0 and wide_h["wrongly_excluded"] == []
    assert not wide_f["wrongly_excluded"]
    text = table(rows)
    assert "| paper_cone5 | off, widened per direction (the default off) | " in text
    assert "| paper_cone5 | on | " in text and "| paper_cone5 | off | " in text
