"""Set-valued isolation (core/isolation.py): minimal consistent hypotheses, the verdict,
the looks' error budget, and the engine never excluding a healthy gyro under two faults."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from helpers import SIGMA, T0_NS, config
from skewed_imu_fdi.core.decision import HypothesisBank
from skewed_imu_fdi.core.engine import FdiEngine
from skewed_imu_fdi.core.engine_report import isolation_price
from skewed_imu_fdi.core.geometry import dodecahedron6
from skewed_imu_fdi.core.isolation import (
    LOOK_OFFSET,
    FaultEvidence,
    IsolationTest,
    capacity,
    in_scope,
    look_alpha,
    look_threshold,
    minimal_consistent,
    next_look,
    verdict,
)


def test_minimal_consistent_drops_supersets_of_consistent_sets() -> None:
    hyps = [(0,), (1,), (2,), (0, 1), (0, 2), (1, 2)]
    cons = np.array([True, False, False, True, True, True])
    # {0} explains: {0,1} and {0,2} are not minimal; {1,2} is (neither 1 nor 2 alone explains)
    assert minimal_consistent(hyps, cons) == ((0,), (1, 2))


def test_verdict_excludes_the_intersection_and_suspects_the_union() -> None:
    v = verdict(((0, 3), (0, 5)), active=range(6))
    assert v.exclude == (0,) and v.suspects == {0, 3, 5}
    v = verdict(((0, 3), (1, 5)), active=range(6))
    assert v.exclude == () and v.suspects == {0, 1, 3, 5}
    v = verdict((), active=(0, 1, 2, 3))  # nothing in scope explains: everything suspect
    assert v.exclude == () and v.suspects == {0, 1, 2, 3} and not v.explained


def test_the_looks_spend_at_most_the_isolation_error() -> None:
    J = 100_000
    total = sum(look_alpha(j, 1e-3) for j in range(1, J + 1))
    # the sum telescopes: what J looks spend, and the tail left for the later ones
    assert total == pytest.approx(1e-3 * (1 - LOOK_OFFSET / (J + LOOK_OFFSET)), rel=1e-9)
    assert total < 1e-3
    early = sum(look_alpha(j, 1e-3) for j in range(1, LOOK_OFFSET + 1))
    assert early == pytest.approx(0.5e-3) and look_alpha(1, 1e-3) < 1e-4
    k, looks = 1, [1]
    while k < 10**6:
        k = next_look(k)
        looks.append(k)
    assert looks[:10] == list(range(1, 11))  # every epoch at first, then 10 % apart
    assert len(looks) < 160
    assert all(b <= math.ceil(a * 1.1) for a, b in itertools.pairwise(looks))


def test_scope_follows_the_redundancy_mode() -> None:
    H = dodecahedron6()[1]
    bank6 = HypothesisBank(H, tuple(range(6)), max_faults=2, false_alarm_probability=1e-8,
                           isolation_probability=1e-8)
    assert bank6.mode == "double_isolation" and capacity(bank6.mode) == 2
    assert bank6.scope.sum() == 6 + 15
    bank5 = HypothesisBank(H, tuple(range(5)), max_faults=2, false_alarm_probability=1e-8,
                           isolation_probability=1e-8)
    # five gyros: a pair leaves no parity relation, it would explain every alarm
    assert bank5.mode == "single_isolation" and bank5.scope.sum() == 5
    assert not in_scope([()], np.array([0]), 2)[0]


def test_rejections_carry_over_to_the_reduced_array() -> None:
    iso = IsolationTest(1e-3)
    hyps6 = [(0,), (1,), (0, 1), (0, 2)]
    iso.push(np.zeros(6), None)
    # {0, 1} rejected on six gyros: the test keeps gyros 2..5
    iso.look(hyps6, np.array([3, 3, 1, 1]), np.array([0.0, 0.0, 1e9, 0.0]), range(6))
    # gyro_1 (index 0) excluded: on five, hypothesis {1} keeps the same gyros 2..5
    hyps5 = [(1,), (2,)]
    cons = iso.consistent(hyps5, np.array([True, True]), (1, 2, 3, 4, 5))
    assert cons.tolist() == [False, True]


def test_an_exclusion_spends_the_failures_of_the_episode() -> None:
    iso = IsolationTest(1e-3)
    iso.reset(2)
    events = np.array([0, 1, 1, 2])  # (), (0,), (1,), (0, 1)
    scope = np.array([False, True, True, True])
    assert iso.scope(events, scope).tolist() == [False, True, True, True]
    iso.spend(1)  # one of a pair went: the rest is one failure, or nothing more
    assert iso.scope(events, scope).tolist() == [True, True, True, False]
    assert not iso.detects(range(1, 6))
    iso.push(np.zeros(6), None)
    iso.look([()], np.array([3]), np.array([1e9]), range(1, 6))  # "nothing more" rejected
    assert iso.detects(range(1, 6)) and not iso.detects(range(2, 6))
    iso.reset(2)
    assert iso.failures == 2 and not iso.spent


@pytest.mark.parametrize("run", [9, 92, 220])
def test_the_rest_of_a_pair_is_found_on_the_reduced_array(run: int) -> None:
    """random7 (a gyro within sin 0.07 of a pair's span), 20σ pairs: once the first gyro is
    excluded (by the episode's test, or by the intermittent count), the second is weighed
    as the one failure left, not against the reduced array's pairs (three failures in one
    episode), and found with the evidence since the detection, even when one epoch's
    detection test no longer alarms."""
    from skewed_imu_fdi.tools import evaluate_isolation as g
    from skewed_imu_fdi.tools.evaluate_settings import Settings

    out = g.run_cell(Settings(runs=1), "random7", 2, 20.0, run)
    r = out["consistent_sets"]
    assert r["full"] and not r["wrong"], out


def test_a_single_fault_leaves_no_suspect_and_the_rate_flows() -> None:
    """On six gyros the episode could take a pair; once the one faulty gyro is excluded,
    "nothing more" explains the rest, so nothing stays suspected and the rate goes on."""
    engine, results = _double_fault_run(3, (20.0,), faulty=(0,), epochs=800)
    assert engine.excluded == [0]
    at = next(j for j, r in enumerate(results) if r.states[0] == "excluded")
    after = results[at + 2:]
    assert all("suspect" not in r.states for r in after)
    assert all(r.rate is not None for r in after)


def _double_fault_run(seed: int, sizes: tuple[float, float], detector: str = "mvt",
                      rule: str = "consistent_sets", epochs: int = 1400, onset: int = 400,
                      faulty: tuple[int, ...] = (0, 3)):
    """Gyros 1 and 4 of the dodecahedron with bias steps of `sizes` σ, static: the engine's
    events, exclusions and per epoch (rate, covariance)."""
    cfg = config("dodecahedron6", detector=detector, isolation_rule=rule)
    engine = FdiEngine(cfg)
    rng = np.random.default_rng(seed)
    M = rng.normal(scale=SIGMA, size=(epochs, 6))
    for f, s in zip(faulty, sizes, strict=True):
        M[onset:, f] += s * SIGMA
    results = [engine.step_array(T0_NS + j * 5_000_000, M[j]) for j in range(epochs)]
    return engine, results


@pytest.mark.parametrize("detector", ["mvt", "glr", "glt"])
def test_two_small_faults_never_exclude_a_healthy_gyro(detector: str) -> None:
    """4σ and 3.2σ on gyros 1 and 4 (the paper's case (e) scaled down): the former rule
    excluded gyro_2 or gyro_6 in most runs; now nothing healthy goes, and the pair is found."""
    for seed in range(1, 6):
        engine, results = _double_fault_run(seed, (4.0, 3.2), detector)
        assert set(engine.excluded) <= {0, 3}, (detector, seed, engine.events)
        assert engine.excluded == [0, 3], (detector, seed, engine.events)


def test_the_former_rule_blames_a_healthy_gyro_there() -> None:
    wrong = sum(bool(set(_double_fault_run(s, (4.0, 3.2), rule="paper")[0].excluded) - {0, 3})
                for s in range(1, 11))
    assert wrong >= 2


def test_every_rate_after_the_onset_lies_within_its_covariance() -> None:
    """While the pair is suspected the rate comes from the gyros outside every explanation
    (or none), so it is right, and its covariance says how right."""
    limit = stats.chi2.isf(0.01, 3)
    nees = []
    for seed in range(1, 4):
        _, results = _double_fault_run(seed, (4.0, 3.2))
        first = next(j for j, r in enumerate(results) if r.detected)
        nees += [float(r.rate @ np.linalg.solve(r.rate_covariance, r.rate))  # true rate: 0
                 for r in results[first:] if r.rate is not None]
    assert len(nees) > 2000
    # 1 % expected outside the 99 % ellipsoid: 2 % is 4.5 standard deviations above
    assert np.mean(np.array(nees) > limit) < 0.02


def test_suspects_are_their_own_state_and_are_cleared() -> None:
    """During the episode the suspects show as 'suspect', the rest healthy; the suspects of
    a wrong explanation are back once it is rejected."""
    _, results = _double_fault_run(2, (4.0, 3.2))
    states = [r.states for r in results if r.detected]
    assert any("suspect" in s for s in states)
    assert any(s.count("suspect") < 6 and "suspect" in s for s in states)
    assert results[-1].states == ("excluded", "healthy", "healthy", "excluded", "healthy",
                                  "healthy")


def test_sequential_faults_down_to_detection_only() -> None:
    """Three faults one after another on eight gyros: each isolated in turn, nothing
    healthy excluded."""
    rng = np.random.default_rng(8)
    H = rng.normal(size=(8, 3))
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    ids = [f"g{i}" for i in range(8)]
    from skewed_imu_fdi.core.engine import FdiConfig

    cfg = FdiConfig.from_parameters({"sensor_ids": ids, "sensor_axes": list(H.ravel()),
                                     "noise_stddev": SIGMA})
    engine = FdiEngine(cfg)
    M = np.random.default_rng(9).normal(scale=SIGMA, size=(2400, 8))
    for f, t in ((2, 400), (5, 1000), (7, 1600)):
        M[t:, f] += 15 * SIGMA
    for j in range(M.shape[0]):
        engine.step_array(T0_NS + j * 5_000_000, M[j])
    assert engine.excluded == [2, 5, 7], engine.events
    assert engine.mode == "single_isolation"


def test_the_price_is_stated_per_geometry() -> None:
    """The isolability report and the engine's start-up text name the worst separation."""
    from skewed_imu_fdi.core.isolability import isolability

    cfg = config("dodecahedron6")
    report = isolability(cfg.geometry)
    assert report.pair_separation == pytest.approx((0.5257,) * 6, abs=1e-3)
    assert "sin = 0.526" in report.text()
    price = isolation_price(FdiEngine(cfg))
    assert "sin = 0.526" in price and "3.62 times as many samples" in price
    # five gyros weigh single faults only: nothing to say
    assert isolation_price(FdiEngine(config("cone5"))) == ""
    assert isolability(config("cone5").geometry).pair_separation == ()
    # and under the paper's rule, no price
    assert isolation_price(FdiEngine(config("dodecahedron6",
                                                     isolation_rule="paper"))) == ""


def _evidence_run(rng: np.random.Generator, bias: float, epochs: int, dof: int = 3) -> bool:
    """FaultEvidence over `epochs` unit-noise parity vectors of mean `bias` (on the first
    direction); whether it showed a fault. Its statistic is the χ² of their mean, ×k."""
    ev = FaultEvidence(1e-3)
    shift = np.zeros(dof)
    shift[0] = bias
    for _ in range(epochs):
        if ev.push(rng.standard_normal(dof) + shift, None):
            m = ev.mean()
            ev.look(float(ev.samples * m @ m), dof)
    return ev.shown


def test_fault_evidence_stays_quiet_on_noise_and_shows_a_small_bias() -> None:
    rng = np.random.default_rng(27)
    false = sum(_evidence_run(rng, 0.0, 400) for _ in range(300))
    assert false <= 3  # 300 runs at ≤ 1e-3 each: 0.3 expected
    assert all(_evidence_run(rng, 0.5, 400) for _ in range(20))  # 10σ on the mean by the end
    assert not any(_evidence_run(rng, 0.5, 5) for _ in range(20))  # too few epochs yet


def test_fault_evidence_looks_on_the_isolation_schedule_and_resets() -> None:
    ev = FaultEvidence(1e-3)
    looks = []
    for k in range(1, 200):
        if ev.push(np.full(2, 100.0), np.ones(3)):
            looks.append(k)
            ev.look(float(ev.samples * 2e4), 2)
    expected, k = [], 1
    while k < 200:
        expected.append(k)
        k = next_look(k)
    assert looks == expected and ev.shown
    assert np.allclose(ev.mean_rate(), 1.0)
    ev.reset()
    assert not ev.shown and ev.samples == 0 and ev.looks == 0 and ev.mean_rate() is None
    assert look_threshold(2, 1, 1e-3) == pytest.approx(
        stats.chi2.isf(look_alpha(1, 1e-3), 2))
