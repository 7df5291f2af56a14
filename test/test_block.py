"""Block processing (issue 14): `FdiEngine.step_block` gives what the engine gives epoch by
epoch, on streams built to cross every branch of the bulk path (replay in blocks against
replay epoch by epoch, on every committed bag and scenario file: test_golden.py, with the
helpers here).

What "the same" means (the tolerance README states): the same epochs accepted and rejected,
the same events at the same samples, the same states, modes and excluded sensors, the same
messages at the same stamps, with rates and covariances within 1e-9 of the largest
element and test statistics within STAT_TOLERANCE (χ² units; the thresholds are 10–60),
every other number within 1e-7 relative: the golden set's tolerances
(golden_values.py). The differences are the rounding of matrix products taken over a block
instead of one epoch (BLAS sums them in another order) and of window sums taken as
cumulative sums.
"""

from __future__ import annotations

import math
from pathlib import Path

import golden_values
import numpy as np
import pytest
from golden_values import STAT_ATOL
from rosbags.rosbag2 import Reader

from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.results import QuietRun, StepResult
from skewed_imu_fdi.io.bags import TYPESTORE
from skewed_imu_fdi.tools import bench

#: the largest difference of a test statistic allowed between block and per-epoch (χ²)
STAT_TOLERANCE = STAT_ATOL
RATE_RTOL = golden_values.RATE_RTOL
VALUE_RTOL = golden_values.VALUE_RTOL


def near(a: np.ndarray, b: np.ndarray, rtol: float = RATE_RTOL) -> bool:
    """Within rtol of the largest element (a covariance's off-diagonal terms cancel)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and float(np.max(np.abs(a - b), initial=0.0)) <= \
        rtol * float(np.max(np.abs(b), initial=0.0))


def close(a: float, b: float, rtol: float, atol: float = 0.0) -> bool:
    return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=rtol, abs_tol=atol)


def same_value(a: str, b: str, key: str, status: str = "") -> bool:
    """Two diagnostic values: equal text, or numbers within the tolerance of their kind."""
    if a == b:
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    if "statistic" in key or key == "glr threshold" or status.endswith(": glt dfi"):
        return close(x, y, 0.0, STAT_TOLERANCE)
    return close(x, y, VALUE_RTOL, 1e-300)


def raw_messages(bag: Path) -> dict[str, list[tuple[int, bytes, str]]]:
    """Per topic, (log time, CDR bytes, type) of every message."""
    out: dict[str, list[tuple[int, bytes, str]]] = {}
    with Reader(bag) as r:
        for conn, t, raw in r.messages():
            out.setdefault(conn.topic, []).append((t, bytes(raw), conn.msgtype))
    return out


def assert_same_diagnostics(a: object, b: object, where: str) -> None:
    assert (a.header.stamp.sec, a.header.stamp.nanosec) == \
        (b.header.stamp.sec, b.header.stamp.nanosec), where
    assert [s.name for s in a.status] == [s.name for s in b.status], where
    for x, y in zip(a.status, b.status, strict=True):
        assert (x.level, x.message, x.hardware_id) == (y.level, y.message, y.hardware_id), \
            f"{where}: {x.name}"
        assert [v.key for v in x.values] == [v.key for v in y.values], f"{where}: {x.name}"
        for u, v in zip(x.values, y.values, strict=True):
            assert same_value(u.value, v.value, u.key, x.name), f"{where}: {x.name} {u.key}: " \
                f"{u.value} != {v.value}"


#: the doubles a sensor_msgs/Imu ends with: orientation, its covariance, angular_velocity,
#: its covariance, linear_acceleration, its covariance
IMU_DOUBLES = 37


def imu_values(raw: list[bytes]) -> np.ndarray:
    """N × 37: the doubles of each CDR sensor_msgs/Imu (little endian, all of one layout)."""
    body = 8 * IMU_DOUBLES
    return np.frombuffer(b"".join(r[-body:] for r in raw), dtype="<f8").reshape(-1, 37)


def assert_same_outputs(block: Path, per_epoch: Path, case: str) -> None:
    """Every output message of replay in blocks against replay epoch by epoch."""
    got, want = raw_messages(block), raw_messages(per_epoch)
    assert sorted(got) == sorted(want), case
    with Reader(block) as a, Reader(per_epoch) as b:  # the bags' time ranges and counts
        assert (a.start_time, a.end_time, a.duration, a.message_count) == \
            (b.start_time, b.end_time, b.duration, b.message_count), f"{case}: metadata"
    for topic in want:
        g, w = got[topic], want[topic]
        assert [t for t, _, _ in g] == [t for t, _, _ in w], f"{case}: {topic} log times"
        if topic == "/fdi/imu":
            # the header bytes (stamp, frame_id) equal; the rate and its covariance near
            assert [r[: -8 * IMU_DOUBLES] for _, r, _ in g] == \
                [r[: -8 * IMU_DOUBLES] for _, r, _ in w], case
            a, b = imu_values([r for _, r, _ in g]), imu_values([r for _, r, _ in w])
            for cols in (slice(0, 13), slice(25, 37)):  # not provided: -1 and zeros
                assert np.array_equal(a[:, cols], b[:, cols]), case
            for cols in (slice(13, 16), slice(16, 25)):  # the rate, its covariance
                scale = np.max(np.abs(b[:, cols]), axis=1)
                err = np.max(np.abs(a[:, cols] - b[:, cols]), axis=1)
                bad = np.flatnonzero(err > RATE_RTOL * scale)
                assert not bad.size, f"{case}: fdi/imu message {bad[:5]}"
            continue
        for (t, ra, ty), (_, rb, _) in zip(g, w, strict=True):
            if ra != rb:
                assert_same_diagnostics(TYPESTORE.deserialize_cdr(ra, ty),
                                        TYPESTORE.deserialize_cdr(rb, ty),
                                        f"{case}: {topic} at {t}")


def assert_same_summary(got: dict, want: dict, case: str) -> None:
    assert sorted(got) == sorted(want), case
    for key, value in want.items():
        if isinstance(value, float):
            assert close(got[key], value, VALUE_RTOL), f"{case}: {key}"
        else:
            assert got[key] == value, f"{case}: {key}"


# ------------------------------------------------------------------------- the engine
def assert_same_results(got: list[StepResult], want: list[StepResult]) -> None:
    assert len(got) == len(want)
    for x, y in zip(got, want, strict=True):
        where = f"sample {y.sample}"
        assert (x.stamp_ns, x.sample, x.accepted, x.reason, x.states, x.events, x.detected,
                x.mode, x.calibrating) == \
            (y.stamp_ns, y.sample, y.accepted, y.reason, y.states, y.events, y.detected,
             y.mode, y.calibrating), where
        assert (x.glr is None) == (y.glr is None), where
        if y.glr is not None:  # (G, h, k): G to the statistics' tolerance
            assert x.glr[1:] == y.glr[1:] and close(x.glr[0], y.glr[0], 0.0,
                                                    STAT_TOLERANCE), where
        assert (x.rate is None) == (y.rate is None), where
        if y.rate is not None:
            assert near(x.rate, y.rate) and near(x.rate_covariance, y.rate_covariance), where
        for a, b in ((x.statistics, y.statistics), (x.snapshot_statistics,
                                                    y.snapshot_statistics)):
            assert (a is None) == (b is None), where
            if b is not None:
                assert a.shape == b.shape and np.allclose(a, b, rtol=0.0,
                                                          atol=STAT_TOLERANCE), where
        assert (x.dfi is None) == (y.dfi is None) and (y.dfi is None or np.allclose(
            x.dfi, y.dfi, rtol=0.0, atol=STAT_TOLERANCE)), where
        assert (x.bank is None) == (y.bank is None) and \
            (y.bank is None or x.bank.active == y.bank.active), where


def run_both(config: FdiConfig, stamps: np.ndarray, readings: np.ndarray, block: int = 1000
             ) -> tuple[FdiEngine, list[StepResult], FdiEngine, list[StepResult], int]:
    """Per epoch and in blocks of `block`: the engines, their results, and how many epochs
    the blocks processed in bulk."""
    ref = FdiEngine(config)
    want = [ref.step_array(int(s), readings[j]) for j, s in enumerate(stamps)]
    eng = FdiEngine(config)
    got: list[StepResult] = []
    bulk = 0
    for i in range(0, len(stamps), block):
        res = eng.step_block(stamps[i : i + block], readings[i : i + block])
        bulk += sum(len(p) for p in res.pieces if isinstance(p, QuietRun))
        got.extend(res.results())
    return ref, want, eng, got, bulk


def assert_same_engines(a: FdiEngine, b: FdiEngine) -> None:
    assert a.events == b.events and a.excluded == b.excluded and a.states == b.states
    assert a.sample == b.sample and a.rejected == b.rejected
    assert_same_summary(a.summary(), b.summary(), "summary")
    assert np.allclose(a.tested.statistics, b.tested.statistics, rtol=0.0, atol=STAT_TOLERANCE)


def stream(n: int, epochs: int, compensation: bool, **params: object
           ) -> tuple[FdiConfig, np.ndarray, np.ndarray]:
    scen = bench.scenario(n, epochs, compensation)
    sim = scen.run()
    config = FdiConfig.from_parameters({**bench.shared_parameters(n, compensation), **params})
    return config, np.asarray(scen.stamps_ns(sim.t), dtype=np.int64), sim.readings.copy()


@pytest.mark.parametrize(("n", "compensation", "params"), [
    (6, False, {}), (6, True, {}), (5, False, {}), (12, False, {}), (8, True, {}),
    (6, False, {"detector": "glt"}), (6, True, {"detector": "glt", "snapshot_test": False}),
    (6, True, {"detector": "glr"}), (5, False, {"detector": "glr", "glr_window": 100}),
    (6, False, {"glitch_samples": 0}),
])
def test_step_block_equals_step_array_through_faults_and_bad_input(
        n: int, compensation: bool, params: dict) -> None:
    """A healthy start, a one-epoch glitch, a short burst, missing and non-physical readings,
    a duplicate and a backwards stamp, a gap, then a lasting bias fault (isolated), all in
    one stream cut into blocks that do not line up with any of it."""
    config, stamps, m = stream(n, 9000, compensation, **params)
    sigma = config.model.noise_stddev
    m[3001, 2] += 400 * sigma  # a glitch
    m[3500:3503, 1] += 300 * sigma  # a burst the glitch gate holds out
    m[4000, 0] = np.nan  # a silent gyro
    m[4200, 3] = 1e6  # a non-physical reading
    stamps[4400] = stamps[4399]  # a duplicate stamp
    stamps[4600] = stamps[4598]  # a stamp backwards
    stamps[5000:] += 2_000_000_000  # a gap: the window starts afresh
    m[7000:, 1] += 60 * sigma  # a lasting fault
    ref, want, eng, got, bulk = run_both(config, stamps, m, block=777)
    assert_same_results(got, want)
    assert_same_engines(eng, ref)
    assert [e.kind for e in ref.events][-2:] == ["detected", "isolated"]
    assert 1 in ref.excluded and ref.rejected  # (no glitch gate: the glitch isolates too)
    assert bulk > 0.5 * len(stamps)  # the quiet stretches did go in bulk


def test_step_block_without_statistics_keeps_the_engine_state() -> None:
    """statistics=False: the quiet runs carry no per-epoch statistics, the rest is the same,
    and so is the engine's state (its last statistics included)."""
    config, stamps, m = stream(16, 3000, False)
    m[2000:, 4] += 80 * config.model.noise_stddev
    ref = FdiEngine(config)
    want = [ref.step_array(int(s), m[j]) for j, s in enumerate(stamps)]
    eng = FdiEngine(config)
    res = eng.step_block(stamps, m, statistics=False)
    got = list(res.results())
    assert any(isinstance(p, QuietRun) and p.statistics is None for p in res.pieces)
    assert [r.events for r in got] == [r.events for r in want]
    for x, y in zip(got, want, strict=True):
        assert x.states == y.states and (x.rate is None) == (y.rate is None)
    assert_same_engines(eng, ref)


def test_step_block_until_stops_after_the_epoch_asked_for() -> None:
    config, stamps, m = stream(6, 2000, False)
    m[1500:, 0] += 60 * config.model.noise_stddev
    eng = FdiEngine(config)
    first = eng.step_block(stamps, m, until=lambda r: bool(r.events))
    assert first.events and first.events[0].kind == "detected"
    assert len(first) == first.events[0].sample + 1 < len(stamps)
    assert list(first.results())[-1].events == tuple(first.events)


def test_step_block_refuses_readings_that_do_not_match_the_stamps() -> None:
    config, stamps, m = stream(6, 10, False)
    with pytest.raises(ValueError, match="readings of shape"):
        FdiEngine(config).step_block(stamps, m[:, :5])
    with pytest.raises(ValueError, match="readings of shape"):
        FdiEngine(config).step_block(stamps[:5], m)


def test_the_diagnostics_schedule_finds_the_next_epoch_it_is_due_at() -> None:
    from skewed_imu_fdi.outputs.reporting import DiagnosticsSchedule

    stamps = np.arange(0, 1_000_000_000, 1_000_000, dtype=np.int64) + 5  # 1 kHz, 1 s
    sched = DiagnosticsSchedule(10.0)
    i, due = 0, []
    while i < stamps.size:
        j = sched.next_due(stamps, i)
        # nothing before j is due, j is (unless it is the last, with nothing due)
        assert not any(stamps[i:j] - (sched._last or 0) >= sched.period_ns) or \
            sched._last is None
        if sched.due(int(stamps[j]), False):
            due.append(j)
        i = j + 1
    assert due == list(range(0, 1000, 100))
    assert DiagnosticsSchedule(0.0).next_due(stamps, 0) == 0  # the first is always due
