"""Compensation filter (paper section 4): Joseph-form EKF, constant thresholds that hold
under sensor errors while the array maneuvers, faults isolated and not learned away."""

from __future__ import annotations

import itertools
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
from skewed_imu_fdi.core.unobservable import Unobservable
from skewed_imu_fdi.outputs.reporting import WARN, diagnostic_statuses
from skewed_imu_fdi.sim.sensor_model import Fault, Motion, SensorErrors, effective_axes, simulate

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
    assert f is not None and f.layout.N == 3 + 5  # ω and the biases only: zero priors are left out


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
        frozen_before = f.x[f.layout.owner == 3].copy()
        lin = f.linearise(m, active)
        f.update(lin, freeze_errors=bool(rng.random() < 0.2),
                 excluded=() if len(active) == 6 else (3,))
        assert np.array_equal(f.P, f.P.T)
        assert np.linalg.eigvalsh(f.P).min() > 0.0, j
        if len(active) == 5:
            np.testing.assert_array_equal(f.x[f.layout.owner == 3], frozen_before)


def test_filter_learns_what_parity_sees() -> None:
    """After 10 s of maneuvering, the errors' effect on parity is compensated 100-fold."""
    cfg = _config("dodecahedron6")
    engine, sim, _ = _run(cfg, seed=6, duration=10.0)
    f = engine.filter
    V = potter(cfg.geometry.H)
    e = sim.errors
    true_err = SensorErrors(e.scale_factor, e.misalignment, e.bias)
    from skewed_imu_fdi.sim.sensor_model import effective_axes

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
    defaults raise no alarm. Uncompensated and unwidened, the same data exceeds it nearly
    always and the FDI raises false alarms (by default compensation off widens each
    direction by the priors: test_robust_parity)."""
    p = 0.05
    counts = {}
    for comp in ("auto", "off"):
        cfg = _config(name, compensation=comp, parity_widening="max_eigenvalue")
        engine = FdiEngine(cfg)
        errors = SensorErrors.draw(cfg.geometry.n, np.random.default_rng(7), MIS, SF, BIAS)
        sim = simulate(cfg.geometry, rate_hz=200.0, duration=60.0, noise_stddev=SIGMA,
                       errors=errors, motion=MANEUVER, rng=np.random.default_rng(8))
        k = cfg.detection.window
        exceed = trials = 0
        for j, m in enumerate(sim.readings):
            q95 = stats.chi2.isf(p, int(engine.bank.dof[0]))  # of the current sensor set
            res = engine.step_array(T0_NS + j * 5_000_000, m)
            if not engine.calibrating and j % k == 0 and engine.sample > 10 * k:
                exceed += bool(res.statistics[0] > q95)
                trials += 1
        counts[comp] = (exceed, trials, [e.kind for e in engine.events])
    exceed, trials, events = counts["auto"]
    assert trials > 200
    tol = 4.5 * np.sqrt(trials * p * (1 - p))
    assert p * trials / 4 <= exceed <= p * trials + tol, counts
    assert events == []
    exceed_off, trials_off, events_off = counts["off"]
    assert exceed_off > 0.9 * trials_off, counts
    assert "detected" in events_off  # a false alarm: what compensation prevents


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
    array = diagnostic_statuses(fresh.status(), fresh.config, "fdi_node")[-1]
    assert array.level == WARN and "calibrating" in array.message
    assert ("compensation", "calibrating") in array.values


def test_isolation_statistics_use_chi_square_thresholds_with_compensation() -> None:
    cfg = _config("dodecahedron6")
    engine = FdiEngine(cfg)
    assert engine.bank.thresholds[0] == pytest.approx(stats.chi2.isf(0.5e-8, 3))


@pytest.mark.parametrize("explicit", [True, False])
def test_a_deferred_filter_update_gives_the_same_results(explicit: bool) -> None:
    """step_array(defer=True) leaves the update for the engine's next call (fdi_node
    publishes the rate first): the next step, or `status`: every result, event and estimate
    is the same as without."""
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
            engine.status()
    engine.status()
    assert engine.excluded_ids == ["gyro_3"] and engine.calibrated_at is not None
    ref_engine, _, _ = _run(cfg, seed=21, duration=4.0,
                            faults=[Fault("gyro_3", "bias", 2.5, 40 * SIGMA)])
    np.testing.assert_array_equal(engine.filter.x, ref_engine.filter.x)
    np.testing.assert_array_equal(engine.filter.P, ref_engine.filter.P)
    assert engine.summary() == ref_engine.summary()


# --------------------------------------------------------------- honest at every epoch
def _still_start(name: str, seed: int, still: float = 3.0, duration: float = 10.0,
                 **kw: object) -> tuple[FdiEngine, list, np.ndarray]:
    """A robot still at power-up, then turning at a few tenths of rad/s (noise 1e-4 rad/s,
    ten times the paper's misalignment, biases of 5 σ)."""
    sigma = 1e-4
    cfg = FdiConfig.from_parameters({
        **geometry_params(name), "noise_stddev": sigma, "misalignment_stddev": MIS,
        "scale_factor_stddev": SF, "bias_stddev": 5 * sigma, **kw})
    g = cfg.geometry
    errors = SensorErrors.draw(g.n, np.random.default_rng([seed, 1]), MIS, SF, 5 * sigma)
    motion = Motion("sinusoid", amplitude=(0.3, 0.2, 0.1), frequency=(0.3, 0.5, 0.7),
                    phase=(0.0, 1.0, 2.0), start=still)
    sim = simulate(g, rate_hz=200.0, duration=duration, noise_stddev=sigma, errors=errors,
                   motion=motion, rng=np.random.default_rng([seed, 2]))
    engine = FdiEngine(cfg)
    results = []
    for t, m in zip(sim.t, sim.readings, strict=True):
        results.append((engine.step_array(T0_NS + int(round(t * 1e9)), m),
                        engine.mdf_widening, engine.widened,
                        diagnostic_statuses(engine.status(), engine.config, "fdi_node")[-1]
                        if round(t * 200) % 20 == 0 else None))
    return engine, results, sim.t


@pytest.mark.parametrize("name", ["dodecahedron6", "cone5"])
def test_a_still_start_then_a_turn_raises_nothing_and_says_it_is_less_sensitive(
        name: str) -> None:
    """Still at power-up, misalignment and scale factors are unobservable; the filter is
    calibrated for that motion within about a second. The first turn uncovers them: the
    tests widen at the turn's rates (no alarm), and the summary diagnostic says the FDI is
    less sensitive until the filter has learnt them; then the widening settles."""
    engine, results, t = _still_start(name, seed=3, duration=15.0)
    assert engine.events == [] and engine.excluded_ids == []
    assert engine.calibrated_at is not None and (engine.calibrated_at[0] - T0_NS) / 1e9 < 3.0
    widening = np.array([w for _, w, _, _ in results])
    widened = np.array([x for _, _, x, _ in results])
    still = (t > 2.0) & (t < 3.0)
    turn = (t >= 3.0) & (t < 4.0)
    assert widening[still].max() < 1.5 and not widened[still].any()
    assert widening[turn].max() > 1.5 and widened[turn].any()
    assert np.median(widening[t > 14.0]) < 1.35
    told = [s for (_, _, x, s) in results if s is not None and x]
    assert told and all(s.level == WARN and "less sensitive" in s.message for s in told)


def test_the_widening_is_the_error_covariance_at_the_epochs_own_rate() -> None:
    """The snapshot test's widening is λ_max of W Φ(ω) P_θ Φ(ω)ᵀ Wᵀ / σ² at this epoch's
    rate, and the window test's at the window-mean rate (Φ is affine in ω), computed here
    from the filter's covariance and Jacobian directly."""
    engine, _, _ = _still_start("dodecahedron6", seed=1, duration=4.0)
    flt = engine.filter
    lin = engine.compensation.lin
    sigma = engine.sigma
    for w in (np.zeros(3), np.array([0.3, -0.2, 0.1]), np.array([2.0, 1.0, -0.5])):
        Jw = flt.error_jacobian(lin.active, w)
        C = lin.W @ Jw @ flt.P[3:, 3:] @ Jw.T @ lin.W.T / sigma**2
        exact = float(np.linalg.eigvalsh(C)[-1])
        got = engine.compensation.errors.parity_uncertainty(w, 1000, 0)
        assert got == pytest.approx(exact, rel=0.05) and got >= exact * (1 - 1e-9)
    window = engine.tests.window
    wbar = window.mean_rate()
    np.testing.assert_allclose(wbar, window.w[: window.count].mean(0))
    Jw = flt.error_jacobian(lin.active, wbar)
    C = lin.W @ Jw @ flt.P[3:, 3:] @ Jw.T @ lin.W.T / sigma**2
    k = window.count
    lam = float(np.linalg.eigvalsh(C)[-1]) + engine.compensation.calibration.staleness**2 / k
    assert engine.tested.widening == pytest.approx(np.sqrt(1 + k * lam), rel=0.05)


def test_bias_random_walk_keeps_the_filter_tracking_drift() -> None:
    """With bias_random_walk the bias covariance reaches a steady state instead of
    collapsing, and the estimate follows a drifting bias; with constant biases it keeps
    shrinking."""
    q = 2e-6
    H = np.array(geometry_params("dodecahedron6")["sensor_axes"]).reshape(6, 3)
    out = {}
    for walk in (0.0, q):
        flt = CompensationFilter(H, noise_stddev=1e-4, misalignment_stddev=0.0,
                                 scale_factor_stddev=0.0, bias_stddev=5e-4,
                                 bias_random_walk=walk, rate_process_noise=1.0)
        assert flt.layout.bias_random_walk == walk
        rng = np.random.default_rng(0)
        bias = rng.normal(0.0, 5e-4, 6)
        err = []
        for j in range(6000):  # 300 s, one update every 0.05 s (compensation_period 10)
            bias = bias + rng.normal(0.0, q * np.sqrt(0.05), 6)
            m = H @ np.array([0.3, -0.2, 0.1]) + bias + rng.normal(0.0, 1e-4, 6)
            flt.predict(T0_NS + j * 50_000_000)
            flt.update(flt.linearise(m, tuple(range(6))), freeze_errors=False, excluded=())
            err.append(potter(H) @ (flt.biases() - bias))
        V = potter(H)
        Pb = flt.P[flt.layout.i_b, flt.layout.i_b] * flt.layout.sd_b**2
        sd = np.sqrt(np.diag(V @ Pb @ V.T))  # what parity sees of the bias uncertainty
        out[walk] = (sd, np.array(err))
    sd_walk, err_walk = out[q]
    sd_const, err_const = out[0.0]
    # steady state of a walk q seen through parity every Δ = 0.05 s: about sqrt(q σ sqrt(Δ))
    steady = np.sqrt(q * 1e-4 * np.sqrt(0.05))
    assert np.all((sd_walk > 0.5 * steady) & (sd_walk < 2 * steady)), (sd_walk, steady)
    assert np.all(sd_const < 0.5 * sd_walk)  # constant biases: the covariance collapses
    # the estimate error stays at that steady state with the walk, and is larger without it
    # (the drift of the last minutes is unmodelled)
    rms_walk = np.sqrt(np.mean(err_walk[-1000:] ** 2))
    rms_const = np.sqrt(np.mean(err_const[-1000:] ** 2))
    assert rms_walk < 2 * sd_walk.max() and rms_const > 1.5 * rms_walk


def test_bias_random_walk_alone_turns_the_compensation_on() -> None:
    cfg = FdiConfig.from_parameters({**geometry_params("cone5"), "noise_stddev": 1e-4,
                                     "bias_random_walk": 2e-6})
    assert cfg.compensation_enabled
    engine = FdiEngine(cfg)
    assert engine.filter is not None and engine.filter.layout.sd_b == 2e-6
    # no initial prior: the biases start known (zero) and walk from there
    np.testing.assert_array_equal(np.diag(engine.filter.P)[engine.filter.layout.i_b], 0.0)


@pytest.mark.parametrize(("scenario_name", "bound"), [
    ("still_start_dodecahedron6", 1.0), ("maneuvering_ardrone_dodecahedron6", 1.0),
    ("maneuvering_recording_dodecahedron6", 0.1)])
def test_field_scenario_files_isolate_their_fault_and_nothing_else(scenario_name: str,
                                                                    bound: float) -> None:
    """The installed scenario files of a still start and of the two real recordings' motion,
    replayed through the FDI their own parameter file configures (shared parameters only):
    nothing before the fault, the faulty gyro and only it isolated within the bound."""
    from skewed_imu_fdi.cli.replay import fdi_config_from_file

    path = REPO / "config" / "scenarios" / f"{scenario_name}.yaml"
    scenario, _ = load_scenario(path)
    sim = scenario.run()
    engine = FdiEngine(fdi_config_from_file(path))
    stamps = scenario.stamps_ns(sim.t)
    for j, m in enumerate(sim.readings):
        engine.step_array(int(stamps[j]), m)
    fault = scenario.faults[0]
    start_ns = int(round((scenario.start_time + fault.start) * 1e9))
    assert all(e.stamp_ns >= start_ns for e in engine.events), engine.events
    iso = [e for e in engine.events if e.kind == "isolated"]
    assert [e.sensors for e in iso] == [(fault.sensor,)], engine.events
    assert (iso[0].stamp_ns - start_ns) / 1e9 <= bound


def test_the_drift_scenario_file_sets_a_matching_random_walk() -> None:
    path = REPO / "config" / "scenarios" / "drift_dodecahedron6.yaml"
    scenario, warnings = load_scenario(path)
    assert warnings == [] and scenario.bias_random_walk == 2e-6
    from skewed_imu_fdi.cli.replay import fdi_config_from_file

    assert fdi_config_from_file(path).model.bias_random_walk == 2e-6
    assert scenario.faults[0].kind == "ramp" and scenario.faults[0].start == 1200.0


PAPER_SIGMA = 6.87e-8  # the paper's noise (variance 1.55e-11 (°/s)²), rad/s


def _innovation_consistency(name: str, runs: int, constrained: bool,
                            monkeypatch: pytest.MonkeyPatch) -> np.ndarray:
    """Mean normalised parity innovation per run over epochs 100–400 of a start-up at ten
    times the paper's misalignment with the paper's noise, the array turning from the first
    epoch (the condition of claim (c) while calibrating)."""
    if not constrained:
        monkeypatch.setattr(Unobservable, "at_prior", lambda self, f, a: None)
    g = Geometry.from_parameters(**geometry_params(name))
    motion = Motion("sinusoid", amplitude=(0.05, 0.05, 0.5), frequency=(0.3, 0.5, 0.7))
    out = []
    for seed in range(runs):
        errors = SensorErrors.draw(g.n, np.random.default_rng([seed, 11]), MIS, SF, 6.98e-7)
        sim = simulate(g, rate_hz=200.0, duration=2.0, noise_stddev=PAPER_SIGMA,
                       errors=errors, motion=motion, rng=np.random.default_rng([seed, 12]))
        f = CompensationFilter(g.H, noise_stddev=PAPER_SIGMA, misalignment_stddev=MIS,
                               scale_factor_stddev=SF, bias_stddev=6.98e-7,
                               rate_process_noise=10.0)
        active = tuple(range(g.n))
        nis = []
        for j, m in enumerate(sim.readings):
            f.predict(T0_NS + j * 5_000_000)
            lin = f.linearise(m, active)
            nu = lin.W @ lin.innovation
            nis.append(float(nu @ np.linalg.solve(lin.Sp, nu)))
            f.update(lin, freeze_errors=False, excluded=())
        out.append(np.mean(nis[100:]))
    return np.array(out)


@pytest.mark.parametrize("name", ["dodecahedron6", "cone5"])
def test_the_start_up_stays_consistent_at_ten_times_the_misalignment(
        name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The parity innovation's normalised square averages its n − 3 degrees of freedom in
    every run once the filter is going, with the paper's noise (65 times smaller than the
    misalignment's second-order effect): all 12 runs within 30 %. The EKF whose updates
    leave spurious information along the directions parity cannot see (no
    `Unobservable.at_prior`) does not: a third of its runs or more beyond that, one at
    2.5 times or more (measured: 3.0–29.1 on the dodecahedron, 2.0–5.7 on the cone; with
    the second-order term left out of the parity noise, 3.1–19.4 and 2.0–49.7)."""
    dof = Geometry.from_parameters(**geometry_params(name)).n - 3
    consistent = _innovation_consistency(name, 12, True, monkeypatch)
    assert np.all(np.abs(consistent / dof - 1.0) < 0.3), consistent
    plain = _innovation_consistency(name, 12, False, monkeypatch)
    assert np.sum(plain > 1.3 * dof) >= 4, plain
    assert plain.max() > 2.5 * dof, plain


def test_the_unobservable_directions_keep_their_prior() -> None:
    """After any update, the covariance along the directions the parity part cannot see at
    the estimate is the prior's and uncorrelated with the rest (and with ω); they are the
    directions the next linearisation's parity Jacobian is blind to."""
    g = Geometry.from_parameters(**geometry_params("dodecahedron6"))
    errors = SensorErrors.draw(6, np.random.default_rng(21), MIS, SF, BIAS)
    sim = simulate(g, rate_hz=200.0, duration=1.0, noise_stddev=SIGMA, errors=errors,
                   motion=MANEUVER, rng=np.random.default_rng(22))
    f = CompensationFilter(g.H, noise_stddev=SIGMA, misalignment_stddev=MIS,
                           scale_factor_stddev=SF, bias_stddev=BIAS, rate_process_noise=10.0,
                           bias_random_walk=1e-6)
    active = tuple(range(6))
    for j, m in enumerate(sim.readings):
        f.predict(T0_NS + j * 5_000_000)
        f.update(f.linearise(m, active), freeze_errors=j % 7 == 3, excluded=())
    Nm = f.unobservable_at_estimate(active)
    # a common linear map of the axes (9), biases in range (3)
    assert Nm.shape == (f.layout.N - 3, 12)
    np.testing.assert_allclose(Nm.T @ Nm, np.eye(12), atol=1e-12)
    d = f.layout.P0.copy()  # the priors, the biases' grown by their walk over the 199 steps
    d[f.layout.i_b] += (1e-6 / BIAS) ** 2 * (len(sim.readings) - 1) * 5e-3
    prior = np.diag(d)
    np.testing.assert_allclose(Nm.T @ f.P[3:, 3:] @ Nm, Nm.T @ prior[3:, 3:] @ Nm, atol=1e-9)
    Pc = np.eye(f.layout.N - 3) - Nm @ Nm.T
    np.testing.assert_allclose(Pc @ f.P[3:, 3:] @ Nm, 0.0, atol=1e-9)
    np.testing.assert_allclose(f.P[:3, 3:] @ Nm, 0.0, atol=1e-9)
    lin = f.linearise(sim.readings[-1], active)
    scale = np.abs(lin.Jp[:, 3:]).max()
    assert np.abs(lin.Jp[:, 3:] @ Nm).max() < 1e-6 * scale
    for w in (np.array([1.0, 0.0, 0.0]), np.array([0.3, -2.0, 0.7])):
        Jw = f.error_jacobian(active, w)
        assert np.abs(lin.W @ Jw @ Nm).max() < 1e-9 * np.abs(lin.W @ Jw).max()


def test_with_three_sensors_left_the_filter_updates_the_rate_only() -> None:
    """Down to three active sensors there is no parity: the update informs ω alone, and
    what was learnt of the three's errors is kept (nothing is reset)."""
    g = Geometry.from_parameters(**geometry_params("dodecahedron6"))
    errors = SensorErrors.draw(6, np.random.default_rng(23), MIS, SF, BIAS)
    sim = simulate(g, rate_hz=200.0, duration=1.0, noise_stddev=SIGMA, errors=errors,
                   motion=MANEUVER, rng=np.random.default_rng(24))
    f = CompensationFilter(g.H, noise_stddev=SIGMA, misalignment_stddev=MIS,
                           scale_factor_stddev=SF, bias_stddev=BIAS, rate_process_noise=10.0)
    for j, m in enumerate(sim.readings[:100]):
        f.predict(T0_NS + j * 5_000_000)
        f.update(f.linearise(m, tuple(range(6))), freeze_errors=False, excluded=())
    three = (0, 2, 4)
    Nm = f.unobservable_at_estimate(three)
    own = np.isin(f.layout.owner[3:], three)
    assert Nm.shape[1] == int(own.sum()) and np.allclose(Nm[~own], 0.0)
    Pee = f.P[3:, 3:].copy()
    x = f.x[3:].copy()
    for j, m in enumerate(sim.readings[100:], start=100):
        f.predict(T0_NS + j * 5_000_000)
        lin = f.linearise(m, three)
        assert lin.W.shape[0] == 0
        f.update(lin, freeze_errors=False, excluded=(1, 3, 5))
    np.testing.assert_array_equal(f.x[3:], x)
    np.testing.assert_array_equal(f.P[3:, 3:], Pee)


def test_the_second_order_covariance_is_what_the_linearisation_leaves_out() -> None:
    """Errors drawn from the filter's covariance at a 0.5 rad/s turn, the paper's noise: the
    parity of the exact readings less the linearised measurement's prediction has the
    covariance `second_order_covariance` states (Monte Carlo, 4000 draws, within 15 %): at
    the priors, eleven times the noise's own."""
    from skewed_imu_fdi.sim.sensor_model import effective_axes

    cfg = FdiConfig.from_parameters({**geometry_params("cone5"), "noise_stddev": 6.9e-8,
                                     "misalignment_stddev": 3.1416e-4,
                                     "scale_factor_stddev": 1e-3, "bias_stddev": 7e-7})
    g = cfg.geometry
    f = CompensationFilter(g.H, noise_stddev=6.9e-8, misalignment_stddev=3.1416e-4,
                           scale_factor_stddev=1e-3, bias_stddev=7e-7, rate_process_noise=1.0)
    rng = np.random.default_rng(16)
    w = np.array([0.05, 0.1, 0.5])
    active = tuple(range(g.n))
    lin0 = f.linearise(g.H @ w, active)
    idx = f.index(active)
    S = f.second_order_covariance(idx, lin0.W, lin0.J, lin0.A_pinv, lin0.AtA_inv, lin0.rate)
    Nm = f.unobservable_at_estimate(active)
    Pc = np.eye(f.layout.N - 3) - Nm @ Nm.T
    res = []
    for _ in range(4000):
        # the prior (unit variance in scaled states) on what the parity can see: along N(x̂)
        # an error is absorbed by the rate exactly, not at first order only
        d = Pc @ rng.standard_normal(f.layout.N - 3)
        lay = f.layout
        e = SensorErrors(d[lay.i_s.start - 3:lay.i_s.stop - 3] * 1e-3,
                         d[lay.i_m.start - 3:lay.i_m.stop - 3].reshape(g.n, 2) * 3.1416e-4,
                         d[lay.i_b.start - 3:lay.i_b.stop - 3] * 7e-7)
        n = rng.normal(0.0, 6.9e-8, g.n)
        m = effective_axes(g.H, e) @ w + e.bias + n
        lin = f.linearise(m, active)
        x = np.concatenate([w, d])
        # the parity the filter sees, less its linear prediction and the noise's own share
        res.append(lin.W @ lin.innovation - lin.Jp @ (x - f.x) - lin.W @ n / 6.9e-8)
    emp = np.cov(np.array(res).T)
    # 10.8, 13.1 measured against 11.1, 12.4 stated (the noise's own variance is 1)
    np.testing.assert_allclose(emp, S, rtol=0, atol=0.15 * np.diag(S).max())
    assert np.diag(S).min() > 10.0


def _second_order_direct(f: CompensationFilter, active: tuple[int, ...],
                         lin) -> np.ndarray:
    """The second-order covariance with each T_r written out (ne × ne) and the traces
    taken directly, as its docstring states them."""
    sig = f.sigma
    W, w = lin.W, lin.rate
    Nm = f.unobservable_now(active)
    Pe = f.P[3:, 3:]
    Pe = (np.eye(len(Pe)) - Nm @ Nm.T) @ Pe @ (np.eye(len(Pe)) - Nm @ Nm.T)
    G = lin.A_pinv @ lin.J[:, 3:] * sig
    phi = f.error_jacobian_basis(active)[1:]
    M = np.einsum("rn,kne->kre", W, phi)
    T = -np.einsum("kre,kf->ref", M, G)
    lay = f.layout
    if lay.sd_s > 0 and lay.sd_m > 0:
        for i, s in enumerate(active):
            for j, U in enumerate((f.est.U0, f.est.U1)):
                T[:, lay.i_s.start - 3 + s, lay.i_m.start - 3 + 2 * s + j] += (
                    W[:, i] * lay.sd_s * lay.sd_m * (U[s] @ w))
    r = W.shape[0]
    S = np.zeros((r, r))
    for a in range(r):
        for b in range(r):
            S[a, b] = (np.trace(T[a] @ Pe @ T[b].T @ Pe) + np.trace(T[a] @ Pe @ T[b] @ Pe)
                       + sum(sig * sig * lin.AtA_inv[k, m] * (M[k] @ Pe @ M[m].T)[a, b]
                             for k in range(3) for m in range(3)))
    return 0.5 * (S + S.T) / (sig * sig)


@pytest.mark.parametrize("name", ["cone5", "dodecahedron6", "random8"])
@pytest.mark.parametrize("errors", ["all", "no scale factors", "no misalignments"])
def test_the_second_order_covariance_equals_its_traces_taken_directly(
        name: str, errors: str) -> None:
    """Through T_r's low-rank structure (T_r = L_r Qᵀ, q = 3 + n_a columns) the covariance
    is the one of the traces over the full T_r, to rounding, on a correlated covariance, at
    an estimate away from zero and with a sensor excluded."""
    if name == "random8":
        rng = np.random.default_rng(80)
        H = rng.normal(size=(8, 3))
        H /= np.linalg.norm(H, axis=1, keepdims=True)
    else:
        H = Geometry.from_parameters(**geometry_params(name)).H
    n = H.shape[0]
    f = CompensationFilter(H, noise_stddev=SIGMA,
                           misalignment_stddev=0.0 if errors == "no misalignments" else MIS,
                           scale_factor_stddev=0.0 if errors == "no scale factors" else SF,
                           bias_stddev=BIAS, rate_process_noise=1.0)
    rng = np.random.default_rng([81, n])
    N = f.layout.N
    f.x[3:] = rng.normal(size=N - 3)
    f.est.refresh(f.x)
    B = rng.normal(size=(N, N))
    f.P = B @ B.T / N + np.eye(N)
    w = np.array([0.4, -1.1, 0.7])
    for active in (tuple(range(n)), tuple(range(1, n))):
        lin = f.linearise(f.effective_axes() @ w + f.biases(), active)
        S = f.second_order_covariance(f.index(active), lin.W, lin.J, lin.A_pinv,
                                      lin.AtA_inv, lin.rate)
        ref = _second_order_direct(f, active, lin)
        assert np.abs(ref).max() > 1e-3  # not vanishing (the noise's own is 1)
        np.testing.assert_allclose(S, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def _turning_dodecahedron(seed: int) -> tuple:
    """0.2 s of the maneuver at ten times the paper's misalignment, and a filter for it."""
    g = Geometry.from_parameters(**geometry_params("dodecahedron6"))
    errors = SensorErrors.draw(6, np.random.default_rng(seed), MIS, SF, BIAS)
    sim = simulate(g, rate_hz=200.0, duration=0.2, noise_stddev=SIGMA, errors=errors,
                   motion=MANEUVER, rng=np.random.default_rng(seed + 1))
    f = CompensationFilter(g.H, noise_stddev=SIGMA, misalignment_stddev=MIS,
                           scale_factor_stddev=SF, bias_stddev=BIAS, rate_process_noise=10.0)
    return sim, f


def test_the_second_order_covariance_leaves_out_what_parity_cannot_see() -> None:
    """An error along N(x̂) (a common map of the axes) is absorbed by the rate: the
    second-order covariance does not grow with its prior, and the N(x̂) it uses after an
    update (kept from the update) is the one at the estimate."""
    sim, f = _turning_dodecahedron(31)
    active = tuple(range(6))
    for j, m in enumerate(sim.readings):
        f.predict(T0_NS + j * 5_000_000)
        f.update(f.linearise(m, active), freeze_errors=False, excluded=())
    np.testing.assert_array_equal(f.unobservable_now(active),
                                  f.unobservable_at_estimate(active))
    lin = f.linearise(sim.readings[-1], active)
    idx = f.index(active)
    S = f.second_order_covariance(idx, lin.W, lin.J, lin.A_pinv, lin.AtA_inv, lin.rate)
    Nm = f.unobservable_at_estimate(active)
    f.P[3:, 3:] += 1e4 * Nm @ Nm.T  # a hundred times the prior's spread along N(x̂)
    S_wide = f.second_order_covariance(idx, lin.W, lin.J, lin.A_pinv, lin.AtA_inv, lin.rate)
    np.testing.assert_allclose(S_wide, S, rtol=1e-6, atol=1e-9 * np.abs(S).max())
    f.P[3:, 3:] *= 4.0  # everywhere (what is along N(x̂) does not count)
    S4 = f.second_order_covariance(idx, lin.W, lin.J, lin.A_pinv, lin.AtA_inv, lin.rate)
    # quadratic in P but for the noise's share (linear): here all but 0.03 % of it
    assert 15.0 * np.trace(S) < np.trace(S4) <= 16.0 * np.trace(S)


def test_the_unobservable_basis_it_uses_follows_the_estimate() -> None:
    """The N(x̂) kept from the last update is used only while the estimate and the active
    set are the ones it was taken at: after a frozen update (no parity update, same x̂), a
    gyro's restart (its states back to zero) and with a gyro excluded, the basis used is the
    one at the estimate."""
    sim, f = _turning_dodecahedron(33)
    active = tuple(range(6))

    def same_span(a: np.ndarray, b: np.ndarray) -> None:
        assert a.shape == b.shape
        np.testing.assert_allclose(a @ a.T, b @ b.T, atol=1e-9)

    for j, m in enumerate(sim.readings):
        f.predict(T0_NS + j * 5_000_000)
        f.update(f.linearise(m, active), freeze_errors=j % 5 == 4, excluded=())
        same_span(f.unobservable_now(active), f.unobservable_at_estimate(active))
    f.restart_sensor(2)
    same_span(f.unobservable_now(active), f.unobservable_at_estimate(active))
    fewer = (0, 1, 3, 4, 5)
    same_span(f.unobservable_now(fewer), f.unobservable_at_estimate(fewer))
    Nf, Na = f.unobservable_now(fewer), f.unobservable_now(active)
    assert not np.allclose(Nf @ Nf.T, Na @ Na.T, atol=1e-3)  # not the cached one


def test_in_a_steady_turn_the_parity_noise_is_pessimistic_never_optimistic() -> None:
    """A steady 0.5 rad/s turn with the paper's noise and priors on the cone: the
    linearisation's second-order term follows the rate, so here it is nearly constant and
    the filter absorbs it, while the noise model takes it as white at its start-up size (the
    rate error's directions are never learnt in a steady turn). The parity innovation's
    normalised square, averaged over epochs 100–600 of each of 6 runs, is then below its
    n − 3 = 2 degrees of freedom (measured 0.22–1.19), never above it by more than 30 %
    (without the term it averages about 2: 1.9–2.1 in other seeds)."""
    sig, mis, sf, b = 6.9e-8, 3.1416e-4, 1e-3, 7e-7
    g = Geometry.from_parameters(**geometry_params("cone5"))
    w = np.array([0.05, 0.1, 0.5])
    active = tuple(range(g.n))
    means = []
    for seed in range(6):
        rng = np.random.default_rng([seed, 41])
        e = SensorErrors.draw(g.n, rng, mis, sf, b)
        A = effective_axes(g.H, e)
        f = CompensationFilter(g.H, noise_stddev=sig, misalignment_stddev=mis,
                               scale_factor_stddev=sf, bias_stddev=b, rate_process_noise=1.0)
        nis = []
        for j in range(601):
            f.predict(T0_NS + j * 5_000_000)
            lin = f.linearise(A @ w + e.bias + rng.normal(0.0, sig, g.n), active)
            nu = lin.W @ lin.innovation
            nis.append(float(nu @ np.linalg.solve(lin.Sp, nu)))
            f.update(lin, freeze_errors=False, excluded=())
        means.append(np.mean(nis[100:]))
    means = np.array(means)
    assert np.all(means < 1.3 * 2), means
    assert np.all(means > 0.05 * 2), means
    assert np.mean(means) < 2.0, means


def test_the_built_unobservable_directions_span_what_parity_cannot_see() -> None:
    """N(x̂) built from the nine axis maps and three biases spans the null space of the
    parity's map of the error states (found by SVD) for every active set of four or more
    sensors, on the cone, the dodecahedron and a random array, with and without biases."""
    from skewed_imu_fdi.core import unobservable
    from skewed_imu_fdi.tools.bench import geometry as random_geometry

    rng = np.random.default_rng(5)
    arrays = [Geometry.from_parameters(**geometry_params(name)).H
              for name in ("cone5", "dodecahedron6")]
    arrays.append(np.asarray(random_geometry(8)[1], dtype=float).reshape(-1, 3))
    for H in arrays:
        for bias in (1e-6, 0.0):
            f = CompensationFilter(H, noise_stddev=1e-4, misalignment_stddev=3e-3,
                                   scale_factor_stddev=1e-3, bias_stddev=bias,
                                   rate_process_noise=1.0)
            f.x[3:] = 2.0 * rng.standard_normal(f.layout.N - 3)  # far from the priors
            f.est.refresh(f.x)
            lay = f.layout
            for k in range(4, H.shape[0] + 1):
                for active in itertools.combinations(range(H.shape[0]), k):
                    built = f.unobservable_at_estimate(active)
                    idx = f.index(active)
                    A = f.est.A[idx.list]
                    W = idx.V - idx.V @ A @ np.linalg.pinv(A)
                    r = W.shape[0]
                    L = np.zeros((4 * r, lay.N - 3))
                    rows, cols = np.divmod(idx.flat, lay.N)
                    L[: 3 * r, cols - 3] = np.einsum("rc,cd->rdc", W[:, rows],
                                                     f.est.stack[idx.stack_rows]
                                                     ).reshape(3 * r, -1)
                    if lay.sd_b > 0:
                        L[3 * r:, lay.i_b.start - 3 + np.asarray(active)] = W * lay.sd_b
                    found = unobservable._null_basis(f, L, list(active))
                    assert built.shape == found.shape == (lay.N - 3, 12 if bias else 9)
                    np.testing.assert_allclose(built.T @ built, np.eye(built.shape[1]),
                                               atol=1e-12)
                    np.testing.assert_allclose(built @ built.T, found @ found.T, atol=1e-12)
