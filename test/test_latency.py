"""LatencyMeter: percentiles from log-spaced bins, within half a bin of the exact ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skewed_imu_fdi.nodes.latency import (
    HI_S,
    LATENCIES,
    LO_S,
    PER_DECADE,
    LatencyAccount,
    LatencyMeter,
)

HALF_BIN = 10.0 ** (0.5 / PER_DECADE)  # a percentile is within this factor of the truth


def meter_of(x: np.ndarray) -> LatencyMeter:
    m = LatencyMeter()
    for v in x:
        m.add(float(v))
    return m


@pytest.mark.parametrize("seed", [0, 1])
def test_percentiles_are_within_half_a_bin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.lognormal(mean=math.log(4e-4), sigma=0.8, size=20000)  # around 0.4 ms
    m = meter_of(x)
    assert m.count == x.size and m.max_s == x.max() and m.ahead == 0
    for q in (1.0, 50.0, 90.0, 99.0, 99.9):
        exact = np.percentile(x, q, method="inverted_cdf")
        got = m.percentile(q)
        assert exact / HALF_BIN <= got <= exact * HALF_BIN, (q, exact, got)
    assert m.percentile(100.0) <= m.max_s


def test_empty_meter() -> None:
    m = LatencyMeter()
    assert math.isnan(m.percentile(50.0))
    assert m.summary() == {"count": 0} and m.text() == "none measured"


def test_out_of_range_and_negative_latencies() -> None:
    m = meter_of(np.array([-2e-3, 0.0, 1e-9, 5e3]))
    assert m.ahead == 1 and m.count == 4
    assert m.counts[0] == 3 and m.counts[-1] == 1  # clipped into the end bins
    assert m.percentile(50.0) == LO_S  # the first bin, [0, LO_S], counts as LO_S
    assert m.percentile(100.0) == 5e3  # the last bin, open-ended: the largest value
    assert meter_of(np.array([-1.0])).percentile(50.0) == 0.0  # never above the maximum


def test_merge_equals_one_meter_of_everything() -> None:
    rng = np.random.default_rng(2)
    a, b = rng.exponential(1e-3, 500), rng.exponential(5e-3, 700)
    m = meter_of(a)
    m.merge(meter_of(b))
    ref = meter_of(np.concatenate([a, b]))
    assert m == ref


def test_summary_is_in_milliseconds() -> None:
    m = meter_of(np.full(10, 2e-3))
    s = m.summary()
    assert s["count"] == 10 and s["ahead"] == 0
    assert s["p50_ms"] == pytest.approx(2.0, rel=HALF_BIN - 1) and s["max_ms"] == 2.0
    assert "p99 2 ms" in m.text() and "(10 messages)" in m.text()
    assert LO_S < 2e-3 < HI_S


def test_account_splits_the_latency_and_rolls_into_totals() -> None:
    acc = LatencyAccount()
    t = 1_000_000_000
    acc.taken(t, t + 300_000)  # 0.3 ms after the stamp
    acc.published(t, t + 500_000)  # 0.2 ms later
    recent = acc.roll()
    assert recent["stamp_to_take"].max_s == pytest.approx(3e-4)
    assert recent["take_to_publish"].max_s == pytest.approx(2e-4)
    assert recent["stamp_to_publish"].max_s == pytest.approx(5e-4)
    assert acc.roll()["stamp_to_publish"].count == 0  # the next period starts empty
    total = acc.summary()
    assert {k: v["count"] for k, v in total.items()} == {k: 1 for k in LATENCIES}
    sim = LatencyAccount(wall_stamps=False)  # stamps on /clock: only the processing counts
    sim.taken(t, 5)
    sim.published(t, 7)
    assert {k: v["count"] for k, v in sim.summary().items()} == {
        "stamp_to_publish": 0, "take_to_publish": 1, "stamp_to_take": 0}


def test_far_stamps_stop_the_stamp_timing_until_near_ones_come_back() -> None:
    from skewed_imu_fdi.nodes.latency import FAR_S, NEAR_AGAIN

    acc = LatencyAccount()
    now = 1_800_000_000_000_000_000
    assert acc.taken(now - 1_000_000, now) is None  # 1 ms: timed
    assert acc.taken(now - int(3600e9), now + 1) == pytest.approx(3600.0, rel=1e-6)
    assert acc.far and acc.recent["stamp_to_take"].count == 0  # what was measured: dropped
    for k in range(5):  # said once: the far stamps that follow say nothing (fdi_node logs
        assert acc.taken(now - int(3600e9) + k, now + 2 + k) is None  # what this returns)
    assert acc.recent["stamp_to_take"].count == 0
    for k in range(NEAR_AGAIN - 1):  # a bag republished, then live data
        assert acc.taken(now + k, now + k + 500_000) is None
    assert acc.taken(now, now + 500_000) == pytest.approx(5e-4)
    assert not acc.far and acc.wall_stamps
    acc.taken(now, now + 700_000)
    assert acc.recent["stamp_to_take"].count == 1
    assert acc.taken(now - int(2 * FAR_S * 1e9), now) is not None  # far again: said again
    sim = LatencyAccount(wall_stamps=False)  # /clock: never timed from the stamps
    assert sim.taken(now - int(3600e9), now) is None and not sim.far
