"""sensor_groups: the axes of one IMU fail together. Arrays of ordinary 3-axis IMUs through
the engine: a whole IMU (biased, stuck, dead) or one of its axes fails; three IMUs isolate
the right one and keep the rate within its covariance, two detect and never guess."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import T0_NS
from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.decision import HypothesisBank
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.geometry import Geometry
from skewed_imu_fdi.core.imu_array import EpochSynchronizer, ImuArrayGeometry
from skewed_imu_fdi.core.reconfiguration import redundancy_mode
from skewed_imu_fdi.core.results import StepResult
from skewed_imu_fdi.sim.sensor_model import Fault, Motion, SensorErrors, simulate

SIGMA = 1e-3  # rad/s: a MEMS gyro sample at a few hundred Hz
#: IMU frames in the body frame (x, y, z, w): well apart, as a redundant robot mounts them
ORIENTATIONS = [
    (0.0, 0.0, 0.0, 1.0),
    (0.3535533905932738, 0.3535533905932738, 0.1464466094067262, 0.8535533905932737),
    (-0.2705980500730985, 0.6532814824381882, 0.2705980500730985, 0.6532814824381883),
    (0.5, -0.5, 0.5, 0.5),
]
FAULT_AT = 1.0  # s
MOTION = Motion("sinusoid", amplitude=(0.5, 0.3, 0.2), frequency=(0.4, 0.3, 0.2))


def imus(k: int) -> ImuArrayGeometry:
    names = ["front", "left", "right", "rear"][:k]
    return ImuArrayGeometry.from_parameters(names, np.ravel(ORIENTATIONS[:k]))


def config(g: ImuArrayGeometry, *, groups: bool = True, **kw: object) -> FdiConfig:
    p = {**g.parameters(), "noise_stddev": SIGMA, **kw}
    if not groups:
        del p["sensor_groups"]
    return FdiConfig.from_parameters(p)


def whole_imu(name: str, kind: str, magnitude: float = 0.0) -> list[Fault]:
    return [Fault(f"{name}/{a}", kind, FAULT_AT, magnitude) for a in "xyz"]


def run(g: ImuArrayGeometry, faults: list[Fault], seed: int, *, duration: float = 3.0,
        **kw: object) -> tuple[FdiEngine, list[StepResult], np.ndarray, np.ndarray]:
    geo = Geometry.from_parameters(g.sensor_ids, g.H.ravel())
    sim = simulate(geo, rate_hz=200.0, duration=duration, noise_stddev=SIGMA,
                   errors=SensorErrors.none(geo.n), motion=MOTION, faults=faults,
                   rng=np.random.default_rng(seed))
    engine = FdiEngine(config(g, **kw))
    stamps = T0_NS + np.round(sim.t * 1e9).astype(np.int64)
    results = [engine.step_array(int(s), sim.readings[j]) for j, s in enumerate(stamps)]
    return engine, results, sim.truth, sim.t


def isolations(results: list[StepResult]) -> list[tuple[str, ...]]:
    return [e.sensors for r in results for e in r.events if e.kind == "isolated"]


def assert_rate_within_covariance(results: list[StepResult], truth: np.ndarray,
                                  t: np.ndarray, after: float) -> None:
    checked = 0
    for r, w, tj in zip(results, truth, t, strict=True):
        if tj < after or r.rate is None:
            continue
        err = r.rate - w
        # the error's Mahalanobis length: chi-square with 3 degrees of freedom
        d2 = float(err @ np.linalg.solve(r.rate_covariance, err))
        assert d2 < 30.0, (tj, d2)
        checked += 1
    assert checked > 100


# ------------------------------------------------------------------------- the bank

def test_groups_add_a_hypothesis_per_imu_and_count_failures_by_group() -> None:
    g = imus(3)
    groups = config(g).group_index
    bank = HypothesisBank(g.H, tuple(range(9)), max_faults=2, false_alarm_probability=1e-5,
                          isolation_probability=1e-5, groups=groups)
    plain = HypothesisBank(g.H, tuple(range(9)), max_faults=2, false_alarm_probability=1e-5,
                           isolation_probability=1e-5)
    extra = set(bank.hypotheses) - set(plain.hypotheses)
    # each IMU, and each pair of IMUs (which leaves no parity: it explains any alarm that
    # no single failure explains, so such an alarm is ambiguous, never a wrong isolation)
    assert extra == {(0, 1, 2), (3, 4, 5), (6, 7, 8), (0, 1, 2, 3, 4, 5), (0, 1, 2, 6, 7, 8),
                     (3, 4, 5, 6, 7, 8)}
    dof = dict(zip(bank.hypotheses, bank.dof, strict=True))
    assert dof[(0, 1, 2)] == 3 and dof[(0, 1, 2, 3, 4, 5)] == 0
    by_h = dict(zip(bank.hypotheses, bank.events, strict=True))
    assert by_h[(0, 1, 2)] == 1 and by_h[(0, 1)] == 1 and by_h[(0, 3)] == 2
    assert by_h[(0,)] == 1 and by_h[()] == 0
    # without groups the bank is exactly today's
    assert plain.hypotheses == HypothesisBank(
        g.H, tuple(range(9)), max_faults=2, false_alarm_probability=1e-5,
        isolation_probability=1e-5, groups=tuple(range(9))).hypotheses


@pytest.mark.parametrize(("k", "mode"), [(2, "detection_only"), (3, "single_isolation"),
                                         (4, "double_isolation")])
def test_redundancy_modes_are_stated_for_groups(k: int, mode: str) -> None:
    engine = FdiEngine(config(imus(k)))
    assert engine.mode == mode
    assert redundancy_mode(3 * k) == "double_isolation"  # counted by sensors, it would be


def test_bad_groups_are_refused() -> None:
    g = imus(3)
    with pytest.raises(ConfigError, match="9 sensors"):
        config(g, sensor_groups=["a", "b"])
    with pytest.raises(ConfigError, match="empty group"):
        config(g, sensor_groups=["a"] * 8 + [" "])


# ------------------------------------------------------------------- three IMUs

@pytest.mark.parametrize("imu", ["front", "left", "right"])
@pytest.mark.parametrize(("kind", "magnitude"), [("bias", 20 * SIGMA), ("stuck", 0.0),
                                                 ("dead", 0.0)])
def test_three_imus_isolate_the_failed_imu(imu: str, kind: str, magnitude: float) -> None:
    g = imus(3)
    engine, results, truth, t = run(g, whole_imu(imu, kind, magnitude), seed=11)
    steps = isolations(results)
    # all of it, nothing else; a bias steps every axis at once: one isolation. Stuck under
    # motion, the axes' errors grow apart: the first out of the noise may go first, and the
    # rest of its IMU with the next
    assert sorted(s for step in steps for s in step) == [f"{imu}/{a}" for a in "xyz"]
    assert len(steps) == 1 if kind == "bias" else len(steps) <= 2
    first = next(e for r in results for e in r.events)
    assert (first.stamp_ns - T0_NS) / 1e9 >= FAULT_AT  # nothing before the fault
    assert engine.mode == "detection_only"  # two IMUs left
    assert_rate_within_covariance(results, truth, t, after=FAULT_AT + 0.5)


@pytest.mark.parametrize("imu", ["front", "left", "right"])
def test_three_imus_exclude_only_the_failed_axis(imu: str) -> None:
    g = imus(3)
    engine, results, truth, t = run(g, [Fault(f"{imu}/y", "bias", FAULT_AT, 20 * SIGMA)],
                                    seed=12)
    assert isolations(results) == [(f"{imu}/y",)]
    assert_rate_within_covariance(results, truth, t, after=FAULT_AT + 0.5)


def test_three_imus_stay_quiet_when_healthy() -> None:
    _, results, _, _ = run(imus(3), [], seed=13, duration=5.0)
    assert not [e for r in results for e in r.events]


# -------------------------------------------------------------------- four IMUs

@pytest.mark.parametrize("imu", ["front", "left", "right", "rear"])
@pytest.mark.parametrize(("kind", "magnitude"), [("bias", 20 * SIGMA), ("stuck", 0.0),
                                                 ("dead", 0.0)])
def test_four_imus_isolate_one_failed_imu(imu: str, kind: str, magnitude: float) -> None:
    engine, results, truth, t = run(imus(4), whole_imu(imu, kind, magnitude), seed=15)
    assert sorted(s for step in isolations(results) for s in step) == \
        [f"{imu}/{a}" for a in "xyz"]
    assert all((e.stamp_ns - T0_NS) / 1e9 >= FAULT_AT for r in results for e in r.events)
    assert engine.mode == "single_isolation"  # three IMUs left: one more can be isolated
    assert_rate_within_covariance(results, truth, t, after=FAULT_AT + 0.5)


@pytest.mark.parametrize(("first", "second"), [("front", "rear"), ("left", "right"),
                                               ("rear", "left")])
def test_four_imus_isolate_two_failed_imus_one_after_the_other(first: str,
                                                                second: str) -> None:
    """Four IMUs: double isolation by groups. One IMU fails, then another: both are
    isolated, whole, and the rate comes from the last two within its covariance."""
    faults = whole_imu(first, "bias", 20 * SIGMA) + [
        Fault(f"{second}/{a}", "bias", 2.0, -25 * SIGMA) for a in "xyz"]
    engine, results, truth, t = run(imus(4), faults, seed=16, duration=4.0)
    steps = isolations(results)
    assert sorted(s for step in steps for s in step) == sorted(
        f"{m}/{a}" for m in (first, second) for a in "xyz")
    at = {s: (e.stamp_ns - T0_NS) / 1e9 for r in results for e in r.events
          if e.kind == "isolated" for s in e.sensors}
    assert all(FAULT_AT <= at[f"{first}/{a}"] < 2.0 for a in "xyz")
    assert all(at[f"{second}/{a}"] >= 2.0 for a in "xyz")
    assert engine.mode == "detection_only"  # two IMUs left
    assert_rate_within_covariance(results, truth, t, after=2.5)


# --------------------------------------------------------------------- two IMUs

@pytest.mark.parametrize("faults", [whole_imu("front", "bias", 20 * SIGMA),
                                    whole_imu("left", "dead"),
                                    [Fault("left/x", "bias", FAULT_AT, 20 * SIGMA)]],
                         ids=["front biased", "left dead", "left/x biased"])
def test_two_imus_detect_and_never_guess(faults: list[Fault]) -> None:
    engine, results, _, _ = run(imus(2), faults, seed=14)
    kinds = [e.kind for r in results for e in r.events]
    assert "detected" in kinds
    assert not isolations(results)
    assert not engine.excluded_ids


def test_without_groups_two_imus_would_blame_an_axis() -> None:
    # what sensor_groups is for: a fault of the whole left IMU along front's x axis is, to
    # six independent gyros, a fault of front/x (it is the only single-sensor explanation);
    # the paper's rule blames it, the consistent sets only suspect it beside some pair
    g = imus(2)
    R_left = g.H[3:]  # rows: left's axes in the body frame
    b = 20 * SIGMA * (R_left @ g.H[0])  # left's readings of a rate along front/x
    faults = [Fault(f"left/{a}", "bias", FAULT_AT, float(v)) for a, v in zip("xyz", b,
                                                                             strict=True)]
    _, ungrouped, _, _ = run(g, faults, seed=15, groups=False, isolation_rule="paper")
    assert isolations(ungrouped) == [("front/x",)]  # a healthy gyro blamed
    _, ungrouped, _, _ = run(g, faults, seed=15, groups=False)
    assert not isolations(ungrouped)
    _, grouped, _, _ = run(g, faults, seed=15)
    assert not isolations(grouped)


# ------------------------------------------------- unsynchronised IMUs, end to end

def test_jittered_imus_at_200_to_400_hz_through_the_synchronizer() -> None:
    """Three IMUs at 200, 250 and 400 Hz with 0.2 ms of stamp jitter, interpolated to 200 Hz
    epochs: quiet while healthy, then the right IMU isolated when it fails."""
    g = imus(3)
    rng = np.random.default_rng(21)

    def omega(t: np.ndarray) -> np.ndarray:
        return np.stack([0.5 * np.sin(2 * np.pi * 0.4 * t), 0.3 * np.sin(2 * np.pi * 0.3 * t),
                         0.2 * np.sin(2 * np.pi * 0.2 * t)], axis=-1)

    arrivals = []
    for i, rate in enumerate((200.0, 250.0, 400.0)):
        ts = 100.0 + 0.001 * i + np.arange(0, 4.0, 1 / rate)
        ts = np.sort(ts + rng.normal(scale=2e-4, size=ts.size))
        w = omega(ts) @ g.H[3 * i: 3 * i + 3].T + rng.normal(scale=SIGMA, size=(ts.size, 3))
        if i == 1:
            w[ts >= 100.0 + 2.0] += 20 * SIGMA  # 'left' biased on every axis from 2 s
        arrivals += [(int(round(s * 1e9)), i, v) for s, v in zip(ts, w, strict=True)]
    arrivals.sort(key=lambda a: a[0])
    sync = EpochSynchronizer(3, 200.0, max_sample_gap=0.02, max_latency=0.05)
    engine = FdiEngine(config(g))
    results = []
    for stamp, i, v in arrivals:
        for t, readings in sync.add(i, stamp, v):
            results.append(engine.step_array(t, readings))
    events = [(e.kind, e.sensors, e.stamp_ns / 1e9) for r in results for e in r.events]
    assert events and all(t >= 102.0 for _, _, t in events)  # quiet for the first 2 s
    assert isolations(results) == [("left/x", "left/y", "left/z")]
    assert not engine.rejected and sync.epochs >= 795


@pytest.mark.parametrize("detector", ["glr", "glt"])
def test_the_other_detectors_respect_groups(detector: str) -> None:
    _, results, _, _ = run(imus(3), whole_imu("left", "bias", 20 * SIGMA), seed=16,
                           detector=detector)
    if detector == "glr":  # the sequential detector isolates with the same bank
        assert isolations(results) == [("left/x", "left/y", "left/z")]
    else:  # GLT's single-sensor rule never names a whole IMU, nor a wrong one
        assert all(s.startswith("left/") for step in isolations(results) for s in step)
    _, results, _, _ = run(imus(2), whole_imu("left", "bias", 20 * SIGMA), seed=16,
                           detector=detector)
    assert not isolations(results)


@pytest.mark.parametrize("step", [0.2, 2.0])
def test_an_imu_whose_clock_steps_ahead_is_the_one_excluded(step: float) -> None:
    """Its host's clock is stepped (NTP, PTP) or its driver restarts on another time base:
    its readings are then taken at other times than their stamps say, and parity shows it;
    the two IMUs on time stay in."""
    g = imus(3)
    rng = np.random.default_rng(0)

    def omega(t: np.ndarray) -> np.ndarray:
        return np.stack([0.5 * np.sin(2.5 * t), 0.3 * np.sin(1.9 * t),
                         0.2 * np.sin(1.3 * t)], -1)

    arrivals = []
    for i, rate in enumerate((200.0, 250.0, 400.0)):
        ts = 100.0 + 0.001 * i + np.arange(0, 3.0, 1 / rate)
        w = omega(ts) @ g.H[3 * i: 3 * i + 3].T + rng.normal(scale=SIGMA, size=(ts.size, 3))
        stamps = ts + (step if i == 2 else 0.0) * (ts >= 101.5)  # 'right' steps at 1.5 s
        arrivals += [(true, int(round(s * 1e9)), i, v)
                     for true, s, v in zip(ts, stamps, w, strict=True)]
    arrivals.sort(key=lambda a: a[0])  # they arrive in true time
    sync = EpochSynchronizer(3, 200.0, max_sample_gap=0.02, max_latency=0.05)
    engine = FdiEngine(config(g))
    for _, stamp, i, v in arrivals:
        for t, readings in sync.add(i, stamp, v):
            engine.step_array(t, readings)
    assert engine.excluded_ids == ["right/x", "right/y", "right/z"]


@pytest.mark.parametrize(("sizes", "mode"), [
    ([3, 3, 3], "single_isolation"), ([3, 2, 3], "detection_only"),  # an axis already out
    ([3, 3, 1], "detection_only"),  # two IMUs and a single gyro: the gyro cannot tell them
    ([3, 3, 3, 3], "double_isolation"), ([3, 3, 3, 1], "single_isolation"),
    ([3, 3], "detection_only"), ([1] * 5, "single_isolation"), ([1] * 6, "double_isolation"),
])
def test_a_mode_promises_only_the_isolation_parity_can_give(sizes: list[int],
                                                             mode: str) -> None:
    assert redundancy_mode(sum(sizes), sizes) == mode


def test_an_imu_that_lost_an_axis_leaves_a_mode_that_says_so() -> None:
    engine = FdiEngine(config(imus(3)))
    engine.exclude_by_hand(["left/y"])
    assert engine.mode == "detection_only"
