"""What the Monte Carlo harnesses share (tools/montecarlo.py, tools/limits.py): the arrays and
their seeds, the engine snapshot and runs continued from it, the process pool, and the
physical limits (checked against a seeded simulation of the mean test they describe)."""

from __future__ import annotations

import itertools
import math
import time
import zlib
from typing import Any

import numpy as np
import pytest
from scipy import stats

from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.geometry import projection
from skewed_imu_fdi.core.results import ISOLATED, StepResult
from skewed_imu_fdi.sim.sensor_model import Motion, SensorErrors, simulate
from skewed_imu_fdi.tools import limits, montecarlo
from skewed_imu_fdi.tools.montecarlo import (
    GEOMETRIES,
    SEED,
    EngineSnapshot,
    Run,
    build_geometry,
    engine_parameters,
    run_pool,
    run_seed,
    seed_sequence,
    stamps_of,
    step_stream,
)

NOISE = 1e-5
RATE_HZ = 200.0


def _sim(gname: str, seed: int, duration: float = 2.0) -> Any:
    geom = build_geometry(gname)
    return simulate(geom, rate_hz=RATE_HZ, duration=duration, noise_stddev=NOISE,
                    errors=SensorErrors.none(geom.n), motion=Motion("static"),
                    rng=np.random.default_rng(seed))


def _config(gname: str) -> FdiConfig:
    return FdiConfig.from_parameters(engine_parameters(build_geometry(gname), NOISE))


def _digest(res: StepResult) -> tuple[Any, ...]:
    """An epoch's answer, bit for bit."""
    def raw(x: np.ndarray | None) -> bytes | None:
        return None if x is None else np.asarray(x).tobytes()

    return (res.stamp_ns, res.accepted, res.reason, res.states, res.events, res.mode,
            raw(res.rate), raw(res.rate_covariance), raw(res.statistics))


# ------------------------------------------------------------------------ arrays and seeds
def test_the_geometries_are_built_once_with_unit_axes() -> None:
    assert {g: build_geometry(g).n for g in GEOMETRIES} == \
        {"dodecahedron6": 6, "cone5": 5, "random7": 7}
    assert build_geometry("random7") is build_geometry("random7")  # cached
    H = build_geometry("random7").H
    np.testing.assert_allclose(np.linalg.norm(H, axis=1), 1.0, rtol=1e-12)
    ids, H7 = montecarlo.random7()
    assert ids == [f"gyro_{i}" for i in range(1, 8)]
    np.testing.assert_array_equal(H7, montecarlo.random7()[1])  # the same draw every time
    np.testing.assert_allclose(H7, H, rtol=1e-12)


def test_seeds_are_stable_and_tell_cases_apart() -> None:
    a = seed_sequence("cone5", "clean", 3)
    assert list(a.entropy) == [SEED, zlib.crc32(b"cone5"), zlib.crc32(b"clean"),
                               zlib.crc32(b"3")]
    np.testing.assert_array_equal(a.generate_state(4),
                                  seed_sequence("cone5", "clean", 3).generate_state(4))
    assert not np.array_equal(a.generate_state(4),
                              seed_sequence("cone5", "clean", 4).generate_state(4))
    assert list(run_seed(7, "c", 1, 2, 3).entropy) == [7, ord("c"), 1, 2, 3]
    assert run_seed(7, "c", 1, 2, 3).generate_state(1)[0] != \
        run_seed(7, "c", 1, 2, 4).generate_state(1)[0]


def test_stamps_and_parameters() -> None:
    t = np.arange(4) / RATE_HZ
    assert stamps_of(t).tolist() == [montecarlo.T0_NS + 5_000_000 * i for i in range(4)]
    geom = build_geometry("cone5")
    p = engine_parameters(geom, NOISE)
    assert p["sensor_ids"] == list(geom.sensor_ids) and p["noise_stddev"] == NOISE
    np.testing.assert_array_equal(np.reshape(p["sensor_axes"], (5, 3)), geom.H)


# ---------------------------------------------------------------- the snapshot and runs
def test_a_snapshot_continues_exactly_as_the_engine_would() -> None:
    """Copies of a snapshot are independent, and each continues bit for bit as the engine
    it was taken from (a healthy run, then a bias step of 20 noise sigma on gyro_2)."""
    sim = _sim("dodecahedron6", 11)
    stamps = stamps_of(sim.t)
    readings = sim.readings.copy()
    readings[300:, 1] += 20 * NOISE
    engine = FdiEngine(_config("dodecahedron6"))
    for j in range(200):
        engine.step_array(int(stamps[j]), readings[j])
    snap = EngineSnapshot(engine)
    straight = [_digest(engine.step_array(int(stamps[j]), readings[j]))
                for j in range(200, 400)]
    first, second = snap.engine(), snap.engine()
    assert first is not second and engine.excluded_ids == ["gyro_2"]
    resumed = [_digest(first.step_array(int(stamps[j]), readings[j]))
               for j in range(200, 400)]
    assert resumed == straight
    assert second.excluded_ids == []  # untouched by `first`, and it too continues alike
    assert [_digest(second.step_array(int(stamps[j]), readings[j]))
            for j in range(200, 400)] == straight


def test_step_stream_sends_by_name_what_comes_by_name() -> None:
    geom = build_geometry("cone5")
    sim = _sim("cone5", 3)
    stamps = stamps_of(sim.t)
    by_name = {sid: float(sim.readings[0, i]) for i, sid in enumerate(geom.sensor_ids)}
    stream = [(0, int(stamps[0]), by_name), (1, int(stamps[1]), sim.readings[1])]
    out = list(step_stream(FdiEngine(_config("cone5")), stream))
    ref = FdiEngine(_config("cone5"))
    expect = [ref.step_array(int(stamps[0]), sim.readings[0]),
              ref.step_array(int(stamps[1]), sim.readings[1])]
    assert [j for j, _ in out] == [0, 1]
    assert [_digest(r) for _, r in out] == [_digest(r) for r in expect]


def test_a_run_tries_every_fault_from_the_same_onset() -> None:
    sim = _sim("dodecahedron6", 5)
    stamps = stamps_of(sim.t)
    run = Run(_config("dodecahedron6"), stamps, sim.readings, onset=200)
    assert run.prefix_events == [] and run.calibrating is False
    geom = build_geometry("dodecahedron6")
    b = limits.detection_limit(geom.H, NOISE, 50, 1e-8)

    def isolated(size: float) -> list[tuple[str, ...]]:
        fault = np.zeros(geom.n)
        fault[3] = size * b[3]
        stream = ((j, int(stamps[j]), sim.readings[j] + fault) for j in range(200, 400))
        return [ev.sensors for _, _, r in run.steps(stream) for ev in r.events
                if ev.kind == ISOLATED]

    assert isolated(10.0) == [("gyro_4",)]
    assert isolated(0.0) == []  # the same onset: the first fault left no trace
    assert isolated(10.0) == [("gyro_4",)]


def test_a_prefix_with_a_false_alarm_may_stop_at_it() -> None:
    """`stop_at_event`: the prefix ends at the first epoch that raised an event (a run its
    caller drops); without it, every event up to the onset."""
    sim = _sim("dodecahedron6", 6)
    stamps = stamps_of(sim.t)
    readings = sim.readings.copy()
    readings[50:, 2] += 50 * NOISE  # a fault long before the onset: a detection, then more
    whole = Run(_config("dodecahedron6"), stamps, readings, onset=300)
    first = Run(_config("dodecahedron6"), stamps, readings, onset=300, stop_at_event=True)
    assert len(whole.prefix_events) > len(first.prefix_events) >= 1
    assert first.prefix_events == [e for e in whole.prefix_events
                                   if e.sample == first.prefix_events[0].sample]
    assert first.calibrating is whole.calibrating is False
    clean = Run(_config("dodecahedron6"), stamps, sim.readings, onset=300, stop_at_event=True)
    assert clean.prefix_events == []
    assert [_digest(r) for _, _, r in clean.stepped(sim.readings[300:320], 300)] == \
        [_digest(r) for _, _, r in Run(_config("dodecahedron6"), stamps, sim.readings,
                                       onset=300).stepped(sim.readings[300:320], 300)]


# --------------------------------------------------------------------------- the pool
def _slow_square(x: int) -> int:
    time.sleep(0.02 * (4 - x))  # the first items finish last
    return x * x


@pytest.mark.parametrize("jobs", [1, 2])
def test_the_pool_returns_results_in_item_order(jobs: int) -> None:
    out = run_pool(_slow_square, [0, 1, 2, 3], jobs, desc="test", unit="item", progress=False,
                   weights=[1, 2, 3, 4])
    assert out == [0, 1, 4, 9]


# ------------------------------------------------------------------------------ limits
def test_physical_limit_is_designs_formula() -> None:
    z = stats.norm.isf(1e-8 / 4) + stats.norm.isf(0.1)
    assert limits.physical_limit(np.array([0.5]), 2.0, 50, 1e-8)[0] == \
        pytest.approx(z * 2.0 / math.sqrt(25.0), rel=1e-12)
    for g in GEOMETRIES:
        geom = build_geometry(g)
        np.testing.assert_array_equal(
            limits.detection_limit(geom.H, NOISE, 50, 1e-8),
            limits.physical_limit(geom.fault_visibility, NOISE, 50, 1e-8))


@pytest.mark.parametrize("gname", list(GEOMETRIES))
def test_the_limit_is_detected_with_the_power_it_promises(gname: str) -> None:
    """A seeded simulation of the test the limit describes: the mean of k epochs with the
    bias b_min,j on sensor j, projected on j's parity direction, against the two-sided
    threshold z_{a/2} at a = false_alarm / 2, rejects with probability 0.9."""
    geom = build_geometry(gname)
    k, fa, windows = 50, 1e-8, 20000
    b = limits.detection_limit(geom.H, NOISE, k, fa)
    parity = np.eye(geom.n) - projection(geom.H)
    z = stats.norm.isf(fa / 4)
    rng = np.random.default_rng(np.random.SeedSequence([12, geom.n]))
    for j in range(geom.n):
        mean = rng.normal(0.0, NOISE / math.sqrt(k), (windows, geom.n))
        mean[:, j] += b[j]
        t = (mean @ parity[:, j]) / (NOISE * math.sqrt(parity[j, j] / k))
        power = float(np.mean(np.abs(t) > z))
        assert power == pytest.approx(limits.POWER, abs=0.01), (j, power)


def _weakest_share(H: np.ndarray, j: int, size: int) -> float:
    """Brute force: min over the sets S of `size` sensors without j of 1 - A^(-S)_jj."""
    n = H.shape[0]
    out = math.inf
    for S in itertools.combinations([i for i in range(n) if i != j], size):
        keep = [i for i in range(n) if i not in S]
        out = min(out, 1.0 - projection(H[keep])[keep.index(j), keep.index(j)])
    return out


@pytest.mark.parametrize("gname", list(GEOMETRIES))
def test_isolation_shares_are_the_weakest_leave_out_share(gname: str) -> None:
    """The weakest test a fault on j must have rejected: every 'without i', and with six or
    more gyros every 'without i+k' too (the pairs are in scope)."""
    H = build_geometry(gname).H
    n = H.shape[0]
    shares = limits.isolation_shares(H)
    for j in range(n):
        brute = min(_weakest_share(H, j, s) for s in ((1, 2) if n >= 6 else (1,)))
        assert shares[j] == pytest.approx(brute, abs=1e-12)
    # a parity space without a sensor lies inside the full one: never a larger share
    assert np.all(shares <= 1.0 - np.diag(projection(H)) + 1e-12)
    ratio = limits.isolation_limit(H, 1.0, 50, 1e-8) / limits.detection_limit(H, 1.0, 50, 1e-8)
    np.testing.assert_allclose(ratio, np.sqrt((1.0 - np.diag(projection(H))) / shares))
    expected = {"dodecahedron6": (1.89, 1.91), "cone5": (1.69, 1.71), "random7": (1.64, 3.38)}
    lo, hi = expected[gname]  # the campaign's docstring
    assert np.all((ratio >= lo) & (ratio <= hi)), ratio


def test_four_sensors_cannot_isolate() -> None:
    H = build_geometry("cone5").H[:4]
    np.testing.assert_array_equal(limits.isolation_shares(H), np.zeros(4))
    assert np.all(np.isinf(limits.isolation_limit(H, NOISE, 50, 1e-8)))
    assert np.all(np.isfinite(limits.detection_limit(H, NOISE, 50, 1e-8)))


def test_lorden_bound() -> None:
    sigma, fa = 3e-6, 1e-8
    # ln(1/a) / (b^2 share / (2 sigma^2)): b = 2 sigma on share 1/2 gives ln(1e8) samples
    assert limits.lorden_bound(2 * sigma, 0.5, sigma, fa) == pytest.approx(math.log(1e8))
    assert limits.lorden_bound(sigma, 0.5, sigma, fa) == \
        pytest.approx(4 * limits.lorden_bound(2 * sigma, 0.5, sigma, fa))
    assert limits.lorden_bound(2 * sigma, 0.25, sigma, 1e-4) == pytest.approx(2 * math.log(1e4))


def test_engine_settings_carry_a_whole_configuration_to_the_workers() -> None:
    from skewed_imu_fdi.core.config import ConfigError
    from skewed_imu_fdi.tools.montecarlo import engine_settings

    assert engine_settings("mvt") == {"detector": "mvt"}
    assert engine_settings("glt;parity_widening=per_direction;parity_dimensions=2") == {
        "detector": "glt", "parity_widening": "per_direction", "parity_dimensions": 2}
    assert engine_settings("mvt;design_rate_stddev=[0.1, 0.1, 1.0]")["design_rate_stddev"] \
        == [0.1, 0.1, 1.0]
    with pytest.raises(ConfigError, match="expected NAME=VALUE"):
        engine_settings("mvt;parity_dimensions")


def test_campaign_refuses_a_bad_setting_before_it_runs(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    from skewed_imu_fdi.tools import campaign

    with pytest.raises(SystemExit) as exc:
        campaign.main(["--set", "parity_dimensions=9", "--quick"])
    assert exc.value.code == 2
    assert "6 sensors have 3 parity directions" in capsys.readouterr().err


def _config_of(gname: str, **extra: Any) -> FdiConfig:
    geom = build_geometry(gname)
    return FdiConfig.from_parameters({**montecarlo.engine_parameters(geom, NOISE),
                                      "misalignment_stddev": 3e-3,
                                      "scale_factor_stddev": 1e-3,
                                      "design_rate_stddev": [0.1, 0.3, 1.0], **extra})


@pytest.mark.parametrize("gname", list(GEOMETRIES))
def test_design_limits_of_the_whole_parity_space_are_the_geometry_s(gname: str) -> None:
    """With every direction tested (the default), the campaign's limits are DESIGN.md's,
    to the bit: parity_dimensions n − 3 keeps them all, and so does any m on a set that
    has no more (a sequence's last sets)."""
    H = build_geometry(gname).H
    n = H.shape[0]
    four = build_geometry("random7").H[:4]
    assert limits.kept_directions(_config_of("random7", parity_dimensions=2),
                                  four) is None
    for pd in (0, n - 3):
        cfg = _config_of(gname, parity_dimensions=pd)
        assert limits.kept_directions(cfg, H) is None
        det, iso = limits.design_limits(cfg, H, NOISE)
        np.testing.assert_array_equal(det, limits.detection_limit(H, NOISE, cfg.detection.window,
                                                                  cfg.detection.false_alarm_probability))
        np.testing.assert_array_equal(iso, limits.isolation_limit(H, NOISE, cfg.detection.window,
                                                                  cfg.detection.false_alarm_probability))


@pytest.mark.parametrize("gname", ["dodecahedron6", "random7"])
def test_design_shares_of_fewer_directions(gname: str) -> None:
    """parity_dimensions m: a fault's share is what the m kept rows see of it, and its
    isolation share what the hardest 'without i' test within them sees; both brute force
    from the kept rows, never above the whole space's."""
    H = build_geometry(gname).H
    n = H.shape[0]
    full_det, full_iso = limits.design_shares(_config_of(gname), H)
    tested = []
    for m in range(1, n - 3):
        try:
            cfg = _config_of(gname, parity_dimensions=m)
        except ConfigError:  # a kept set blind to a sensor (test_robust_parity)
            continue
        tested.append(m)
        V = limits.kept_directions(cfg, H)
        assert V is not None and V.shape == (m, n)
        np.testing.assert_allclose(V @ V.T, np.eye(m), atol=1e-12)
        det, iso = limits.design_shares(cfg, H)
        np.testing.assert_allclose(det, np.sum(V * V, axis=0), atol=1e-12)
        for j in range(n):
            brute = []
            for i in range(n):
                if i == j:
                    continue
                # the kept rows' combinations blind to sensor i, orthonormalised
                c = np.linalg.svd(V[:, [i]].T)[2][1:]
                B = np.linalg.qr((c @ V).T)[0].T if c.shape[0] else np.zeros((0, n))
                brute.append(float(np.sum(B[:, j] ** 2)))
            assert iso[j] == pytest.approx(min(brute), abs=1e-9)
        # within the whole space's single-fault shares (m directions isolate m - 1 faults:
        # these weigh singles only, the whole space pairs too, so full_iso may be smaller)
        single = np.array([_weakest_share(H, j, 1) for j in range(n)])
        assert np.all(det <= full_det + 1e-12) and np.all(iso <= single + 1e-12)
        assert np.all(full_iso <= single + 1e-12)
    assert tested == {"dodecahedron6": [2], "random7": [2, 3]}[gname]
