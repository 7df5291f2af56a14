"""The optimal robust parity made to matter (issue 16): parity_dimensions keeps the m most
robust directions, parity_widening per_direction widens each direction by its own error
variance (the priors without compensation, the filter's remaining uncertainty with it),
and the isolability report states what fewer directions cost."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special

from helpers import SIGMA, run_sim
from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.decision import HypothesisBank
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.geometry import Geometry, cone5, dodecahedron6
from skewed_imu_fdi.core.isolability import isolability
from skewed_imu_fdi.core.parity import (
    error_covariance,
    optimal_robust,
    order_by_robustness,
    reading_error_variances,
    robust_subset_basis,
)
from skewed_imu_fdi.sim.sensor_model import Fault, Motion, SensorErrors, simulate

MISALIGN = math.radians(0.018)  # the paper's
SCALE = 1e-3
BIAS = math.radians(0.00004)


def _bank(H: np.ndarray, **kw: object) -> HypothesisBank:
    return HypothesisBank(H, tuple(range(H.shape[0])), max_faults=2,
                          false_alarm_probability=1e-8, isolation_probability=1e-8, **kw)


def _params(ids: tuple[str, ...], H: np.ndarray, **extra: object) -> dict[str, object]:
    return {"sensor_ids": list(ids), "sensor_axes": H.ravel().tolist(), "noise_stddev": SIGMA,
            **extra}


# ------------------------------------------------------------------------ the design
def test_robust_rows_are_ordered_by_their_error_variance_at_the_design_rate() -> None:
    _, H = dodecahedron6()
    Omega = np.diag([0.1, 0.1, 1.0]) ** 2  # a ground robot: mostly yaw
    Q = error_covariance(H, 10 * MISALIGN, SCALE, Omega)
    V = optimal_robust(H, uncertainty=Q)
    var = np.einsum("ij,jk,ik->i", V, Q, V)
    assert np.all(np.diff(var) >= -1e-18), var  # most robust first
    assert var[-1] > 1.5 * var[0]  # and they really differ at this rate (1.73 times)
    np.testing.assert_allclose(V @ H, 0.0, atol=1e-12)
    np.testing.assert_allclose(V @ V.T, np.eye(3), atol=1e-12)


def test_isotropic_errors_leave_no_direction_more_robust() -> None:
    """The arithmetic behind 'where it cannot help': equal priors and a rate the same on
    every axis give Q = c I, and V Q Vᵀ = c I for every orthonormal parity basis."""
    for _, H in (dodecahedron6(), cone5()):
        Q = error_covariance(H, MISALIGN, SCALE)
        V = optimal_robust(H, uncertainty=Q)
        var = np.einsum("ij,jk,ik->i", V, Q, V)
        np.testing.assert_allclose(var, var[0], rtol=1e-9)


def test_robust_subset_basis_is_blind_to_the_hypothesis_within_the_kept_directions() -> None:
    _, H = dodecahedron6()
    V = optimal_robust(H, uncertainty=error_covariance(H, MISALIGN, SCALE,
                                                        np.diag([0.1, 0.2, 1.0])))[:2]
    for S in ((0,), (3,), (1, 4)):
        B = robust_subset_basis(V, S)
        assert B.shape[0] == 2 - len(S)
        if B.shape[0]:
            np.testing.assert_array_equal(B[:, list(S)], 0.0)
            np.testing.assert_allclose(B @ B.T, np.eye(B.shape[0]), atol=1e-12)
            # inside the span of the kept rows
            np.testing.assert_allclose(B - (B @ V.T) @ V, 0.0, atol=1e-12)


def test_order_by_robustness_rotates_within_the_span() -> None:
    _, H = cone5()
    Q = np.diag([1.0, 2.0, 3.0, 4.0, 5.0])
    V = optimal_robust(H)
    R, var = order_by_robustness(V, Q)
    np.testing.assert_allclose(R.T @ R, V.T @ V, atol=1e-12)  # the same projector
    np.testing.assert_allclose(np.einsum("ij,jk,ik->i", R, Q, R), var, rtol=1e-10)
    assert np.all(np.diff(var) >= 0)


def test_reading_error_variances_match_a_monte_carlo_of_eq_16() -> None:
    from skewed_imu_fdi.sim.sensor_model import effective_axes
    _, H = dodecahedron6()
    w = np.array([0.3, -0.2, 1.0])
    rng = np.random.default_rng(16)
    errs = []
    for _ in range(4000):
        e = SensorErrors.draw(6, rng, misalignment_stddev=MISALIGN, scale_factor_stddev=SCALE,
                              bias_stddev=BIAS)
        errs.append(effective_axes(H, e) @ w + e.bias - H @ w)
    mc = np.var(np.array(errs), axis=0)
    np.testing.assert_allclose(mc, reading_error_variances(H, w, MISALIGN, SCALE, BIAS),
                               rtol=0.1)


# ------------------------------------------------------------------ parity_dimensions
@pytest.mark.parametrize("m", [1, 2])
def test_parity_dimensions_keeps_the_m_most_robust_and_tests_within_them(m: int) -> None:
    _, H = dodecahedron6()
    full = _bank(H, misalignment_stddev=MISALIGN, scale_factor_stddev=SCALE,
                 design_rate_stddev=(0.1, 0.1, 1.0))
    bank = _bank(H, misalignment_stddev=MISALIGN, scale_factor_stddev=SCALE,
                 design_rate_stddev=(0.1, 0.1, 1.0), parity_dimensions=m)
    np.testing.assert_allclose(bank.V, full.V[:m])
    assert bank.design_rows == 3
    for h, d, thr in zip(bank.hypotheses, bank.dof, bank.thresholds, strict=True):
        rank = int(np.sum(np.linalg.svd(bank.V[:, list(h)], compute_uv=False) > 1e-9)) \
            if h else 0
        assert d == m - rank  # generically m − |S|; fewer where S shares a direction
        assert thr == (special.chdtri(int(d), 1e-8) if d else np.inf)


def test_the_isolability_report_states_what_fewer_directions_cost() -> None:
    ids, H = dodecahedron6()
    g = Geometry.from_parameters(ids, H.ravel())
    assert isolability(g).isolable_faults_generic == 2
    # designed for the same rate on every axis: any two of the three directions
    two = isolability(g, 2, error_covariance(H, MISALIGN, SCALE))
    assert (two.parity_dimension, two.detectable_faults, two.isolable_faults_generic) == (2, 2, 1)
    assert "parity_dimensions 2: 2 of the 3" in two.text()
    assert "up to 2 simultaneous faults are isolable for most magnitudes, with these up to 1" \
        in two.text()
    # designed for yaw: the two most robust directions see gyro_1 and gyro_4 along one
    # direction, so a fault on one cannot be told from a fault on the other
    yaw = isolability(g, 2, error_covariance(H, MISALIGN, SCALE, np.diag([0.1, 0.1, 1.0])**2))
    assert yaw.isolable_faults_generic == 0
    assert "cannot tell apart (one parity direction each): gyro_1/gyro_4" in yaw.text()
    one = isolability(g, 1, error_covariance(H, MISALIGN, SCALE))
    assert (one.detectable_faults, one.isolable_faults_generic) == (1, 0)
    assert "single faults: detected, not isolated" in one.text()
    # what one direction sees of each sensor's fault
    assert "fault visibility within the directions kept (of 1 - A_ii): gyro_1=" in one.text()


def test_two_directions_still_isolate_a_single_fault() -> None:
    """Two yaw-designed directions of the dodecahedron isolate a fault on gyro_3 (gyro_1
    and gyro_4 share one direction; one direction is refused: it does not see two)."""
    ids, H = dodecahedron6()
    sim = run_sim(Geometry.from_parameters(ids, H.ravel()),
                  [Fault("gyro_3", "bias", 0.5, 30 * SIGMA)], seed=16, duration=1.5)
    # priors and yaw-heavy design rates: the directions differ, so the m kept are not
    # arbitrary (without them parity_dimensions is refused)
    eng = FdiEngine(FdiConfig.from_parameters(_params(
        ids, H, parity_dimensions=2, misalignment_stddev=MISALIGN,
        scale_factor_stddev=SCALE, design_rate_stddev=[0.1, 0.1, 1.0],
        compensation="off", parity_widening="max_eigenvalue")))
    for j, t in enumerate(sim.t):
        eng.step_array(int(round(t * 1e9)), sim.readings[j])
    assert list(eng.excluded_ids) == ["gyro_3"]


# ------------------------------------------------------------------------ widening
def test_per_row_statistics_widen_each_direction_by_its_own_variance() -> None:
    _, H = dodecahedron6()
    bank = _bank(H, widening="per_direction")
    rng = np.random.default_rng(3)
    z = rng.normal(size=bank.n_rows)
    c = rng.uniform(0, 2, size=bank.n_rows)
    k, s = 50, 0.1
    T = bank.statistics(z, k, s, c)
    rows = np.repeat(np.arange(len(bank.hypotheses)), bank.dof)
    want = np.bincount(rows, weights=k * z**2 / (s * s * (1 + k * c)),
                       minlength=len(bank.hypotheses))
    np.testing.assert_allclose(T, want, rtol=1e-12)
    # no error: the plain test
    np.testing.assert_allclose(bank.statistics(z, k, s, np.zeros(bank.n_rows)),
                               bank.statistics(z, k, s, 0.0), rtol=1e-12)


def test_prior_row_uncertainty_is_each_rows_variance_under_the_priors() -> None:
    _, H = cone5()
    bank = _bank(H, widening="per_direction", misalignment_stddev=MISALIGN,
                 scale_factor_stddev=SCALE, bias_stddev=BIAS)
    w = np.array([0.5, 0.1, -0.3])
    q = reading_error_variances(H, w, MISALIGN, SCALE, BIAS)
    want = np.einsum("ij,j,ij->i", bank.stacked, q, bank.stacked) / SIGMA**2
    np.testing.assert_allclose(bank.prior_row_uncertainty(w, SIGMA), want, rtol=1e-12)


def test_the_filters_row_variances_are_the_diagonal_below_its_largest_eigenvalue() -> None:
    ids, H = dodecahedron6()
    cfg = FdiConfig.from_parameters(_params(ids, H, misalignment_stddev=10 * MISALIGN,
                                            scale_factor_stddev=SCALE, bias_stddev=BIAS,
                                            parity_widening="per_direction"))
    eng = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, seed=4, duration=0.3)
    for j, t in enumerate(sim.t):
        eng.step_array(int(round(t * 1e9)), sim.readings[j])
    errors, lin = eng.compensation.errors, eng.compensation.lin
    for w in (np.zeros(3), np.array([0.5, -0.2, 0.1]), np.array([2.0, 1.0, 3.0])):
        rows = errors.row_uncertainty(lin.W, w)
        lam = errors.parity_uncertainty(w, 10**6, 0)  # exact λ_max
        assert np.all(rows <= lam * (1 + 1e-9) + 1e-30)
        # their sum is the trace of C(ω)
        M = (np.r_[1.0, w] @ errors.parity_factor)
        np.testing.assert_allclose(rows.sum(), M @ M, rtol=1e-9)


def _healthy_still_start(extra: dict[str, object], seed: int) -> FdiEngine:
    """A robot with the paper's gyro errors, compensation off: still, then turning."""
    ids, H = dodecahedron6()
    cfg = FdiConfig.from_parameters(_params(
        ids, H, misalignment_stddev=MISALIGN, scale_factor_stddev=SCALE, bias_stddev=BIAS,
        compensation="off", **extra))
    rng = np.random.default_rng(seed)
    sim = simulate(cfg.geometry, rate_hz=200.0, duration=3.0, noise_stddev=SIGMA,
                   errors=SensorErrors.draw(6, rng, misalignment_stddev=MISALIGN,
                                            scale_factor_stddev=SCALE, bias_stddev=BIAS),
                   motion=Motion("sinusoid", amplitude=(0.0, 0.0, 1.0),
                                 frequency=(0.0, 0.0, 0.5), start=1.0), rng=rng)
    eng = FdiEngine(cfg)
    for j, t in enumerate(sim.t):
        eng.step_array(int(round(t * 1e9)), sim.readings[j])
    return eng


def test_without_compensation_the_priors_widen_each_direction_and_nothing_is_blamed() -> None:
    """A careless but honest user: error priors given, compensation off. The plain test
    blames healthy gyros for their biases; per-direction widening does not."""
    plain = _healthy_still_start({"parity_widening": "max_eigenvalue"}, seed=5)
    assert plain.excluded_ids  # the biases (10 σ) look like faults
    for seed in (5, 6, 7):
        widened = _healthy_still_start({}, seed=seed)  # auto: per_direction here
        assert widened.config.widening == "per_direction"
        assert not widened.excluded_ids and not widened.detected


# ------------------------------------------------------------------------ bad settings
@pytest.mark.parametrize("extra, words", [
    ({"parity_dimensions": 4}, "6 sensors have 3 parity directions"),
    ({"parity_dimensions": 2, "parity_design": "potter"}, "set parity_design optimal_robust"),
    ({"parity_widening": "per_direction", "detector": "glr"}, "not implemented for detector glr"),
    ({"design_rate_stddev": [1.0, 2.0]}, "3 RMS rates"),
    ({"parity_widening": "largest"}, "expected one of: auto, max_eigenvalue, per_direction"),
    ({"parity_dimensions": -1}, "must be >= 0"),
])
def test_bad_parity_settings_are_clear_errors(extra: dict[str, object], words: str) -> None:
    ids, H = dodecahedron6()
    with pytest.raises(ConfigError, match=words):
        FdiConfig.from_parameters(_params(ids, H, **extra))


def test_the_defaults_keep_todays_design() -> None:
    ids, H = dodecahedron6()
    cfg = FdiConfig.from_parameters(_params(ids, H))
    par = cfg.parity
    assert (par.parity_dimensions, par.parity_widening, par.design_rate_stddev) == (0, "auto", ())
    assert cfg.widening == "max_eigenvalue"  # no error priors: nothing to widen by


@pytest.mark.parametrize("extra, widening", [
    ({"compensation": "off", "bias_stddev": BIAS}, "per_direction"),
    ({"compensation": "off", "misalignment_stddev": MISALIGN}, "per_direction"),
    ({"compensation": "off"}, "max_eigenvalue"),  # no priors: no error to widen by
    ({"bias_stddev": BIAS}, "max_eigenvalue"),  # compensation auto: on
    ({"compensation": "off", "bias_stddev": BIAS, "detector": "glr"}, "max_eigenvalue"),
    ({"compensation": "off", "bias_stddev": BIAS, "parity_widening": "max_eigenvalue"},
     "max_eigenvalue"),
])
def test_auto_widens_per_direction_where_the_figures_say_it_helps(
        extra: dict[str, object], widening: str) -> None:
    ids, H = dodecahedron6()
    assert FdiConfig.from_parameters(_params(ids, H, **extra)).widening == widening


def test_fewer_directions_say_their_cost_at_start_up() -> None:
    """A user who sets parity_dimensions is told, in the node's log, which faults it can no
    longer isolate on this geometry."""
    ids, H = dodecahedron6()
    cfg = FdiConfig.from_parameters(_params(ids, H, parity_dimensions=2,
                                            design_rate_stddev=[0.1, 0.1, 1.0],
                                            misalignment_stddev=MISALIGN))
    said = "\n".join(cfg.warnings)
    assert "parity_dimensions 2: 2 of the 3 parity directions tested" in said
    assert "cannot tell apart (one parity direction each): gyro_1/gyro_4" in said
    assert not FdiConfig.from_parameters(_params(ids, H)).warnings


def test_a_design_that_cannot_see_a_sensor_is_refused() -> None:
    """One yaw-designed direction of the dodecahedron does not see gyro_2 and gyro_6 at
    all: their faults would go undetected and into the rate, so it is refused."""
    ids, H = dodecahedron6()
    with pytest.raises(ConfigError, match="do not see gyro_2, gyro_6"):
        FdiConfig.from_parameters(_params(ids, H, parity_dimensions=1,
                                          misalignment_stddev=MISALIGN,
                                          scale_factor_stddev=SCALE,
                                          design_rate_stddev=[0.1, 0.1, 1.0]))


def _tested_and_frozen(dims: int) -> tuple[bool, bool]:
    """random7 with `dims` parity directions, healthy for a second, then one epoch with
    gyro_7 12 σ off: (whether that epoch stays below the tests' suspicion threshold,
    whether the filter froze its errors on it)."""
    from skewed_imu_fdi.tools.montecarlo import build_geometry
    geom = build_geometry("random7")
    eng = FdiEngine(FdiConfig.from_parameters({
        "sensor_ids": list(geom.sensor_ids), "sensor_axes": geom.H.ravel().tolist(),
        "noise_stddev": 1e-5, "misalignment_stddev": 3e-3, "scale_factor_stddev": 1e-3,
        "bias_stddev": 3e-5, "design_rate_stddev": [1.414, 0.707, 0.354],
        "parity_dimensions": dims}))
    sim = run_sim(geom, seed=21, duration=1.0, sigma=1e-5)
    for j in range(sim.t.size - 1):
        eng.step_array(int(round(sim.t[j] * 1e9)), sim.readings[j])
    frozen: list[bool] = []
    update = eng.filter.update

    def spy(lin: object, *, freeze_errors: bool, excluded: tuple[int, ...]) -> None:
        frozen.append(freeze_errors)
        update(lin, freeze_errors=freeze_errors, excluded=excluded)

    eng.filter.update = spy  # type: ignore[method-assign]
    last = sim.readings[-1].copy()
    last[6] += 12 * 1e-5
    res = eng.step_array(int(round(sim.t[-1] * 1e9)), last)
    quiet = eng.redundancy.design.suspicion > float(res.snapshot_statistics[0])
    return quiet, frozen == [True]


def test_the_filter_does_not_learn_what_only_the_dropped_directions_see() -> None:
    """parity_dimensions: the filter learns from the whole parity space, the tests see only
    the kept directions. An epoch whose reading is off along a direction left out (random7
    keeping one: gyro_7 has 0.5 % of its visibility in it) is not suspicious to the tests
    but is to the filter's own innovation: its errors do not learn from it."""
    # one direction: the test does not find it suspicious, the filter's innovation does
    assert _tested_and_frozen(1) == (True, True)
    # all directions: the test itself sees it (no second gate)
    assert _tested_and_frozen(0) == (False, True)
