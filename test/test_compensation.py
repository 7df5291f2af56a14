"""Compensation filter (paper section 4): Joseph-form EKF, constant thresholds that hold
under sensor errors while the array maneuvers, faults isolated and not learned away."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from helpers import T0_NS, geometry_params
from skewed_imu_fdi.cli.simulate import load_scenario
from skewed_imu_fdi.core.compensation import CompensationFilter
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.geometry import Geometry
from skewed_imu_fdi.core.parity import potter
from skewed_imu_fdi.core.sensor_model import Fault, Motion, SensorErrors, simulate
from skewed_imu_fdi.reporting import WARN, diagnostic_statuses

REPO = Path(__file__).resolve().parents[1]
SIGMA = 1e-5  # tactical-grade gyros, rad/s per sample
MIS, SF, BIAS = 3.1416e-3, 1e-3, 3e-5  # ten times the paper's misalignment
MANEUVER = Motion("sinusoid", amplitude=(2.0, 1.0, 0.5), frequency=(0.3, 0.5, 0.7),
                  phase=(0.0, 1.0, 2.0))


def _config(name: str, **kw: object) -> FdiConfig:
    return FdiConfig.from_parameters({
        **geometry_params(name), "noise_stddev": SIGMA, "misalignment_stddev": MIS,
        "scale_factor_stddev": SF, "bias_stddev": BIAS, **kw})


def _run(cfg: FdiConfig, seed: int, duration: float, faults=(), motion: Motion = MANEUVER):
    g = cfg.geometry
    errors = SensorErrors.draw(g.n, np.random.default_rng([seed, 1]), MIS, SF, BIAS)
    sim = simulate(g, rate_hz=200.0, duration=duration, noise_stddev=SIGMA, errors=errors,
                   motion=motion, faults=faults, rng=np.random.default_rng([seed, 2]))
    engine = FdiEngine(cfg)
    results = [engine.step_array(T0_NS + int(round(t * 1e9)), m)
               for t, m in zip(sim.t, sim.readings, strict=True)]
    return engine, sim, results


def test_compensation_switch_follows_the_priors() -> None:
    plain = FdiConfig.from_parameters({**geometry_params("cone5"), "noise_stddev": SIGMA})
    assert FdiEngine(plain).filter is None
    assert FdiEngine(_config("cone5")).filter is not None
    assert FdiEngine(_config("cone5", compensation="off")).filter is None
    forced = FdiConfig.from_parameters({**geometry_params("cone5"), "noise_stddev": SIGMA,
                                        "bias_stddev": BIAS, "compensation": "on"})
    f = FdiEngine(forced).filter
    assert f is not None and f.N == 3 + 5  # ω and the biases only: zero priors are left out


def test_joseph_update_keeps_the_covariance_symmetric_positive_definite() -> None:
    g = Geometry.from_parameters(**{k: v for k, v in geometry_params("dodecahedron6").items()})
    errors = SensorErrors.draw(6, np.random.default_rng(3), MIS, SF, BIAS)
    sim = simulate(g, rate_hz=200.0, duration=6.0, noise_stddev=SIGMA, errors=errors,
                   motion=MANEUVER, rng=np.random.default_rng(4))
    f = CompensationFilter(g.H, noise_stddev=SIGMA, misalignment_stddev=MIS,
                           scale_factor_stddev=SF, bias_stddev=BIAS, rate_process_noise=10.0)
    rng = np.random.default_rng(5)
    active = tuple(range(6))
    for j, m in enumerate(sim.readings):
        if j == 600:
            active = (0, 1, 2, 4, 5)  # an exclusion halfway: sensor 3's states freeze
        f.predict(T0_NS + j * 5_000_000)
        frozen_before = f.x[f.owner == 3].copy()
        lin = f.linearise(m, active)
        f.update(lin, freeze_errors=bool(rng.random() < 0.2),
                 excluded=() if len(active) == 6 else (3,))
        assert np.array_equal(f.P, f.P.T)
        assert np.linalg.eigvalsh(f.P).min() > 0.0, j
        if len(active) == 5:
            np.testing.assert_array_equal(f.x[f.owner == 3], frozen_before)


def test_filter_learns_what_parity_sees() -> None:
    """After 10 s of maneuvering, the errors' effect on parity is compensated 100-fold."""
    cfg = _config("dodecahedron6")
    engine, sim, _ = _run(cfg, seed=6, duration=10.0)
    f = engine.filter
    V = potter(cfg.geometry.H)
    e = sim.errors
    true_err = SensorErrors(e.scale_factor, e.misalignment, e.bias)
    from skewed_imu_fdi.core.sensor_model import effective_axes

    for w in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0]), np.array([0.5, -1.0, 1.0])):
        true = effective_axes(cfg.geometry.H, true_err) @ w + e.bias
        est = f.effective_axes() @ w + f.biases()
        raw = V @ true
        left = V @ (true - est)
        assert np.linalg.norm(left) < np.linalg.norm(raw) / 100
        assert np.linalg.norm(left) < 5 * SIGMA


@pytest.mark.parametrize("name", ["dodecahedron6", "cone5"])
def test_constant_thresholds_hold_with_compensation_and_fail_without(name: str) -> None:
    """Healthy maneuvering data with errors. Compensated, the window statistic follows its
    χ² law: it exceeds the 95 % quantile on 5 % of independent epochs (binomial 4.5 sigma;
    the tests are widened by the estimate uncertainty, so somewhat less is fine) and the
    defaults raise no alarm. Uncompensated, the same data exceeds it nearly always and the
    FDI blames healthy gyros."""
    p = 0.05
    counts = {}
    for comp in ("auto", "off"):
        cfg = _config(name, compensation=comp)
        engine = FdiEngine(cfg)
        errors = SensorErrors.draw(cfg.geometry.n, np.random.default_rng(7), MIS, SF, BIAS)
        sim = simulate(cfg.geometry, rate_hz=200.0, duration=60.0, noise_stddev=SIGMA,
                       errors=errors, motion=MANEUVER, rng=np.random.default_rng(8))
        k = cfg.window
        exceed = trials = 0
        for j, m in enumerate(sim.readings):
            engine.step_array(T0_NS + j * 5_000_000, m)
            if not engine.calibrating and j % k == 0 and engine.sample > 10 * k:
                q95 = stats.chi2.isf(p, int(engine.bank.dof[0]))  # of the current sensor set
                exceed += bool(engine.last_statistics[0] > q95)
                trials += 1
        counts[comp] = (exceed, trials, [e.kind for e in engine.events])
    exceed, trials, events = counts["auto"]
    assert trials > 200
    tol = 4.5 * np.sqrt(trials * p * (1 - p))
    assert p * trials / 4 <= exceed <= p * trials + tol, counts
    assert events == []
    exceed_off, trials_off, events_off = counts["off"]
    assert exceed_off > 0.9 * trials_off, counts
    assert "isolated" in events_off  # a healthy gyro excluded: what compensation prevents


@pytest.mark.parametrize("name", ["dodecahedron6", "cone5"])
def test_scenario_bias_fault_at_20_s_is_isolated(name: str) -> None:
    scenario, _ = load_scenario(REPO / "config" / "scenarios" / f"maneuvering_{name}.yaml")
    cfg = FdiConfig.from_parameters({**geometry_params(name), "noise_stddev": SIGMA,
                                     "misalignment_stddev": scenario.misalignment_stddev,
                                     "scale_factor_stddev": scenario.scale_factor_stddev,
                                     "bias_stddev": scenario.bias_stddev})
    sim = scenario.run()
    engine = FdiEngine(cfg)
    results = [engine.step_array(T0_NS + int(round(t * 1e9)), m)
               for t, m in zip(sim.t, sim.readings, strict=True)]
    faulty = scenario.faults[0].sensor
    iso = [(e.stamp_ns, e.sensors) for e in engine.events if e.kind == "isolated"]
    assert [s for _, s in iso] == [(faulty,)], engine.events
    assert 0 <= (iso[0][0] - T0_NS) / 1e9 - 20.0 <= 0.1
    assert engine.calibrated_at is not None and engine.calibrated_at[0] - T0_NS < 10e9
    after = [(r, sim.truth[j]) for j, r in enumerate(results)
             if sim.t[j] > 20.2 and r.rate is not None]
    assert len(after) > 1500
    nees = [(r.rate - w) @ np.linalg.solve(r.rate_covariance, r.rate - w) for r, w in after]
    assert np.mean(nees) < 3.0 * 3  # one realisation: see the multi-seed test for the mean


def test_reconfigured_rate_is_consistent_with_its_covariance() -> None:
    """NEES of the rate after a compensated isolation, averaged over seeds: χ²(3) has mean
    3; the unobservable errors (a common rotation and scale of the axes, biases in the range
    of H) are carried at their prior, so a realisation may sit below it."""
    means = []
    for name in ("dodecahedron6", "cone5"):
        for seed in range(4):
            cfg = _config(name)
            bad = cfg.sensor_ids[seed % cfg.geometry.n]
            engine, sim, results = _run(cfg, seed=100 + seed, duration=10.0,
                                        faults=[Fault(bad, "bias", 6.0, 25 * SIGMA)])
            assert engine.excluded_ids == [bad]
            nees = [(r.rate - sim.truth[j]) @ np.linalg.solve(r.rate_covariance,
                                                             r.rate - sim.truth[j])
                    for j, r in enumerate(results) if sim.t[j] > 6.2 and r.rate is not None]
            means.append(float(np.mean(nees)))
    grand = float(np.mean(means))
    assert 0.5 < grand < 4.5, means


@pytest.mark.parametrize("motion", ["static", "maneuvering"])
def test_a_10_sigma_step_after_convergence_is_isolated_not_learned(motion: str) -> None:
    if motion == "static":
        sigma = 6.871368e-08  # the paper's configuration
        cfg = FdiConfig.from_parameters({
            **geometry_params("dodecahedron6"), "noise_stddev": sigma,
            "misalignment_stddev": 3.1416e-4, "scale_factor_stddev": 1e-3,
            "bias_stddev": 6.981317e-7, "rate_process_noise": 9.72e-7})
        mot = Motion("static")
        errors = SensorErrors.draw(6, np.random.default_rng(9), 3.1416e-4, 1e-3, 6.981317e-7)
    else:
        sigma = SIGMA
        cfg = _config("dodecahedron6")
        mot = MANEUVER
        errors = SensorErrors.draw(6, np.random.default_rng(9), MIS, SF, BIAS)
    start = 8.0
    sim = simulate(cfg.geometry, rate_hz=200.0, duration=10.0, noise_stddev=sigma,
                   errors=errors, motion=mot, faults=[Fault("gyro_3", "bias", start, 10 * sigma)],
                   rng=np.random.default_rng(10))
    engine = FdiEngine(cfg)
    b_before = None
    for t, m in zip(sim.t, sim.readings, strict=True):
        if b_before is None and t >= start:
            assert engine.calibrated_at is not None  # converged before the fault
            b_before = engine.filter.biases()[2]
        engine.step_array(T0_NS + int(round(t * 1e9)), m)
    assert engine.excluded_ids == ["gyro_3"], engine.events
    assert [e.kind for e in engine.events] == ["detected", "isolated"]
    # the fault went into the tests, not into the bias estimate
    assert abs(engine.filter.biases()[2] - b_before) < sigma


def test_a_fault_during_calibration_is_still_caught() -> None:
    cfg = _config("cone5")
    engine, _, _ = _run(cfg, seed=12, duration=6.0,
                        faults=[Fault("gyro_5", "bias", 0.6, 60 * SIGMA)])
    assert engine.excluded_ids == ["gyro_5"]
    assert engine.calibrated_at is not None


def test_calibration_is_reported() -> None:
    cfg = _config("dodecahedron6")
    engine, sim, results = _run(cfg, seed=13, duration=8.0)
    assert results[0].calibrating
    first = next(j for j, r in enumerate(results) if not r.calibrating)
    assert all(r.calibrating for r in results[:first])
    # calibration ends with the filter update of epoch first - 1, whose own tests and
    # rate came before that update: the epoch after it is the first calibrated one
    assert engine.calibrated_at == (T0_NS + int(round(sim.t[first - 1] * 1e9)), first - 1)
    summary = engine.summary()
    assert summary["compensation"] and not summary["calibrating"]
    assert summary["calibrated"]["sample"] == engine.calibrated_at[1]
    assert engine.events == []
    # diagnostics say so while it lasts
    fresh = FdiEngine(cfg)
    fresh.step_array(T0_NS, sim.readings[0])
    array = diagnostic_statuses(fresh, "fdi_node")[-1]
    assert array.level == WARN and "calibrating" in array.message
    assert ("compensation", "calibrating") in array.values


def test_isolation_statistics_use_chi_square_thresholds_with_compensation() -> None:
    cfg = _config("dodecahedron6")
    engine = FdiEngine(cfg)
    assert engine.bank.thresholds[0] == pytest.approx(stats.chi2.isf(0.5e-8, 3))


@pytest.mark.parametrize("explicit", [True, False])
def test_a_deferred_filter_update_gives_the_same_results(explicit: bool) -> None:
    """step_array(defer=True) leaves the update for complete() (fdi_node publishes the rate
    first) or for the next step: every result, event and estimate is the same as without."""
    cfg = _config("dodecahedron6")
    _, sim, results = _run(cfg, seed=21, duration=4.0,
                           faults=[Fault("gyro_3", "bias", 2.5, 40 * SIGMA)])
    engine = FdiEngine(cfg)
    for t, m, ref in zip(sim.t, sim.readings, results, strict=True):
        res = engine.step_array(T0_NS + int(round(t * 1e9)), m, defer=True)
        assert res.events == ref.events and res.calibrating == ref.calibrating
        if ref.rate is None:
            assert res.rate is None
        else:
            np.testing.assert_array_equal(res.rate, ref.rate)
            np.testing.assert_array_equal(res.rate_covariance, ref.rate_covariance)
        if explicit:
            engine.complete()
    engine.complete()
    assert engine.excluded_ids == ["gyro_3"] and engine.calibrated_at is not None
    ref_engine, _, _ = _run(cfg, seed=21, duration=4.0,
                            faults=[Fault("gyro_3", "bias", 2.5, 40 * SIGMA)])
    np.testing.assert_array_equal(engine.filter.x, ref_engine.filter.x)
    np.testing.assert_array_equal(engine.filter.P, ref_engine.filter.P)
    assert engine.summary() == ref_engine.summary()
