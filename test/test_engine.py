"""The engine: isolation of single and double faults, GLT's weakness, redundancy, rate."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from helpers import SIGMA, T0_NS, config, events_of, feed, run_sim
from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.results import EXCLUDED
from skewed_imu_fdi.sim.sensor_model import Fault

START = 1.25


def _isolations(results):
    return [(t, s) for t, kind, s in events_of(results) if kind == "isolated"]


@pytest.mark.parametrize("name", ["dodecahedron6", "cone5"])
def test_defaults_isolate_a_20_sigma_bias_on_any_sensor_within_0_1_s(name: str) -> None:
    cfg = config(name)
    for i, sid in enumerate(cfg.sensor_ids):
        for seed in (1, 2):
            engine = FdiEngine(cfg)
            results = feed(engine, run_sim(cfg.geometry, [Fault(sid, "bias", START, 20 * SIGMA)],
                                           seed=10 * i + seed))
            iso = _isolations(results)
            assert [s for _, s in iso] == [(sid,)], (sid, seed, events_of(results))
            assert START <= iso[0][0] <= START + 0.1
            assert engine.states[i] == EXCLUDED
            assert engine.mode == ("single_isolation" if name == "dodecahedron6"
                                   else "detection_only")


CASE_E = [Fault("gyro_1", "bias", START, 40 * SIGMA), Fault("gyro_4", "bias", START, 32 * SIGMA)]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_case_e_mvt_isolates_the_pair_glt_names_a_wrong_sensor(seed: int) -> None:
    """The paper's case (e): gyro_1 and gyro_4 fail together."""
    mvt = config("dodecahedron6")
    results = feed(FdiEngine(mvt), run_sim(mvt.geometry, CASE_E, seed=seed))
    assert [s for _, s in _isolations(results)] == [("gyro_1", "gyro_4")]
    glt = config("dodecahedron6", detector="glt")
    results = feed(FdiEngine(glt), run_sim(glt.geometry, CASE_E, seed=seed))
    first = _isolations(results)[0][1]
    assert first not in (("gyro_1",), ("gyro_4",)), first


def test_equal_double_fault_on_the_dodecahedron_is_ambiguous_not_guessed() -> None:
    """Equal biases on gyro_1 and gyro_4 are explained as well by {gyro_2, gyro_6}."""
    cfg = config("dodecahedron6")
    faults = [Fault("gyro_1", "bias", START, 30 * SIGMA),
              Fault("gyro_4", "bias", START, 30 * SIGMA)]
    engine = FdiEngine(cfg)
    results = feed(engine, run_sim(cfg.geometry, faults, seed=4))
    kinds = [k for _, k, _ in events_of(results)]
    assert kinds == ["detected", "ambiguous"]
    amb = [s for _, k, s in events_of(results) if k == "ambiguous"][0]
    assert set(amb) == {"gyro_1", "gyro_2", "gyro_4", "gyro_6"}
    assert engine.excluded == []
    assert results[-1].rate is None  # withheld: the rate would carry the fault


@pytest.mark.parametrize("seed", range(1, 6))
def test_cone_double_fault_is_detected_or_ambiguous_never_isolated_wrongly(seed: int) -> None:
    cfg = config("cone5")
    faults = [Fault("gyro_1", "bias", START, 30 * SIGMA),
              Fault("gyro_2", "bias", START, -18 * SIGMA)]
    engine = FdiEngine(cfg)
    results = feed(engine, run_sim(cfg.geometry, faults, seed=seed))
    evs = events_of(results)
    assert evs and evs[0][1] == "detected"
    assert any(k == "ambiguous" for _, k, _ in evs)
    for _, sensors in _isolations(results):
        assert set(sensors) <= {"gyro_1", "gyro_2"}, evs


def test_healthy_rate_matches_truth_within_its_covariance() -> None:
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, seed=5, duration=20.0)
    results = feed(FdiEngine(cfg), sim)
    err = np.array([r.rate for r in results]) - sim.truth
    cov = results[0].rate_covariance
    np.testing.assert_allclose(cov, SIGMA**2 * np.linalg.inv(cfg.geometry.H.T @ cfg.geometry.H))
    nees = np.einsum("ij,jk,ik->i", err, np.linalg.inv(cov), err)
    # mean NEES of χ²(3) over 4000 epochs: 3 ± 4.5·sqrt(6/4000)
    assert abs(nees.mean() - 3.0) < 4.5 * np.sqrt(6 / nees.size)


def test_rate_after_exclusion_uses_the_healthy_sensors_only() -> None:
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, [Fault("gyro_2", "bias", START, 1e4 * SIGMA)], seed=6)
    engine = FdiEngine(cfg)
    results = feed(engine, sim)
    Hh = np.delete(cfg.geometry.H, 1, axis=0)
    cov = SIGMA**2 * np.linalg.inv(Hh.T @ Hh)
    # until the episode clears (clear_epochs: a window) "nothing more" is one explanation
    # among those the tests still allow, and the covariance holds what they could hide
    settled = START + 0.2 + cfg.detection.window / 200.0
    for j, r in enumerate(results):
        if START + 0.2 < sim.t[j] <= settled and r.rate is not None:
            assert np.all(np.linalg.eigvalsh(r.rate_covariance - cov) > -1e-30)
        elif sim.t[j] > settled:
            np.testing.assert_allclose(r.rate_covariance, cov)
            e = r.rate - sim.truth[j]
            assert e @ np.linalg.solve(cov, e) < stats.chi2.isf(1e-6, 3)
    # from the fault on, every rate that went out is right within its own covariance
    onset = [(j, r) for j, r in enumerate(results) if sim.t[j] >= START and r.rate is not None]
    assert onset
    for j, r in onset:
        e = r.rate - sim.truth[j]
        assert e @ np.linalg.solve(r.rate_covariance, e) < stats.chi2.isf(1e-6, 3), j
    iso = [e for r in results for e in r.events if e.kind == "isolated"]
    assert [e.sensors for e in iso] == [("gyro_2",)]


def test_sequential_faults_six_to_four_then_detection_only() -> None:
    cfg = config("dodecahedron6")
    faults = [Fault("gyro_2", "bias", 1.0, 30 * SIGMA), Fault("gyro_5", "bias", 2.0, 30 * SIGMA),
              Fault("gyro_3", "bias", 3.0, 30 * SIGMA)]
    engine = FdiEngine(cfg)
    results = feed(engine, run_sim(cfg.geometry, faults, seed=7, duration=4.5))
    modes = []
    for r in results:
        if not modes or modes[-1] != r.mode:
            modes.append(r.mode)
    assert modes == ["double_isolation", "single_isolation", "detection_only"]
    assert [s for _, s in _isolations(results)] == [("gyro_2",), ("gyro_5",)]
    kinds_after_3 = [k for t, k, _ in events_of(results) if t >= 3.0]
    assert kinds_after_3 == ["detected", "ambiguous"]  # 4 sensors: detected, not isolated
    # four sensors left: any of them explains the fault
    assert engine.states == ("suspect", EXCLUDED, "suspect", "suspect", EXCLUDED, "suspect")


def test_no_false_alarm_right_after_an_exclusion() -> None:
    """The window is re-projected on the remaining sensors: the old faulty data is gone."""
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, [Fault("gyro_6", "bias", START, 200 * SIGMA)], seed=8)
    results = feed(FdiEngine(cfg), sim)
    assert [k for _, k, _ in events_of(results)] == ["detected", "isolated"]


def test_bad_epochs_are_rejected_and_counted_without_touching_the_state() -> None:
    cfg = config("cone5")
    engine = FdiEngine(cfg)
    m = np.zeros(5)
    assert engine.step_array(T0_NS, m).accepted
    assert not engine.step_array(T0_NS, m).accepted  # duplicate
    assert not engine.step_array(T0_NS - 1, m).accepted  # backwards
    assert not engine.step_array(0, m).accepted  # zero
    bad = m.copy()
    bad[2] = np.nan
    r = engine.step_array(T0_NS + 10, bad)  # one silent sensor: the others give the rate
    assert r.accepted and "gyro_3" in r.reason and r.rate is not None
    Hh = np.delete(cfg.geometry.H, 2, axis=0)
    np.testing.assert_allclose(r.rate_covariance, SIGMA**2 * np.linalg.inv(Hh.T @ Hh))
    assert engine.missing == {"gyro_3": 1}
    r = engine.step(T0_NS + 20, {"gyro_1": 0.0, "nope": 1.0})
    assert not r.accepted and "nope" in r.reason
    assert engine.rejected == {"duplicate_stamp": 1, "stamp_backwards": 1, "bad_stamp": 1,
                               "unknown_names": 1}
    r = engine.step(T0_NS + 30, {s: 0.0 for s in reversed(cfg.sensor_ids)})
    assert r.accepted and r.rate is not None
    assert engine.summary()["samples"] == 7
    r = engine.step_array(T0_NS + 40, np.full(5, np.inf))
    assert not r.accepted and r.rate is None and engine.rejected["no_reading"] == 1


def test_engine_is_deterministic() -> None:
    cfg = config("dodecahedron6")
    sim = run_sim(cfg.geometry, CASE_E, seed=9)
    a, b = FdiEngine(cfg), FdiEngine(cfg)
    ra, rb = feed(a, sim), feed(b, sim)
    assert a.summary() == b.summary()
    for x, y in zip(ra, rb, strict=True):
        assert (x.rate is None and y.rate is None) or np.array_equal(x.rate, y.rate)


def test_opposed_axes_a_fault_is_ambiguous_between_the_pair() -> None:
    """±x, ±y, ±z: without the pair on x the rest cannot see x; a fault on +x is told from
    one on −x by nothing, and the engine says so instead of crashing or guessing."""
    cfg = FdiConfig.from_parameters({
        "sensor_ids": [f"g{i}" for i in range(6)],
        "sensor_axes": [1, 0, 0, 0, 1, 0, 0, 0, 1, -1, 0, 0, 0, -1, 0, 0, 0, -1],
        "noise_stddev": SIGMA})
    faults = [Fault("g0", "bias", START, 50 * SIGMA)]
    engine = FdiEngine(cfg)
    results = feed(engine, run_sim(cfg.geometry, faults, seed=10))
    assert [(k, s) for _, k, s in events_of(results)] == [("detected", ()),
                                                          ("ambiguous", ("g0", "g3"))]
    assert engine.excluded == []


def test_fdi_config_has_one_field_per_parameter_with_the_table_default() -> None:
    """FdiConfig's groups take their defaults from the parameter tables (one source of
    truth), one field per parameter, each in one group; `replaced` changes them by name."""
    import dataclasses

    from skewed_imu_fdi.core.config import FDI_PARAMETERS, SHARED_PARAMETERS
    from skewed_imu_fdi.core.engine import FdiConfig
    from skewed_imu_fdi.core.fdi_config import GROUPS

    table = {s.name: s.default for s in SHARED_PARAMETERS + FDI_PARAMETERS}
    top = {f.name: f.default for f in dataclasses.fields(FdiConfig)}
    fields = {f.name: f.default for cls in GROUPS.values() for f in dataclasses.fields(cls)}
    assert set(top) == {"geometry", "warnings", "frame_id", *GROUPS}
    assert len(fields) + 1 == len(table) - 2  # no parameter in two groups
    fields["frame_id"] = top["frame_id"]
    assert set(fields) == set(table) - {"sensor_ids", "sensor_axes"}
    for name, default in fields.items():
        if name in table and table[name] is not None:
            want = table[name]
            # a list default is a tuple in the frozen config (sensor_groups: [] -> ())
            assert default == (tuple(want) if isinstance(want, list) else want), name
    cfg = config("cone5")
    got = cfg.replaced(window=7, max_rate=3.0, frame_id="x")
    assert (got.detection.window, got.inputs.max_rate, got.frame_id) == (7, 3.0, "x")
    assert got.isolation == cfg.isolation and cfg.detection.window != 7
    with pytest.raises(TypeError, match="no parameter 'windw'"):
        cfg.replaced(windw=7)


def test_the_status_is_a_snapshot_the_engine_does_not_change_later() -> None:
    """The diagnostics are a pure function of `FdiEngine.status()`: what it returned stays as
    it was while the engine runs on (no shared dicts), and it says what the engine knew."""
    import dataclasses

    cfg = config("dodecahedron6")
    engine = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, [Fault("gyro_3", "bias", 1.0, 20 * SIGMA)], seed=3)
    stamps = [T0_NS + int(round(t * 1e9)) for t in sim.t]
    for j in range(100):
        engine.step_array(stamps[j], sim.readings[j])
    engine.step_array(T0_NS - 1, sim.readings[0])  # one rejected epoch (stamp backwards)
    before = engine.status()
    frozen = dataclasses.astuple(before)
    assert before.inputs.rejected == {"stamp_backwards": 1} and before.excluded_ids == ()
    assert before.detection is not None and before.detection[0] < before.detection[1]
    for j in range(100, len(stamps)):
        engine.step_array(stamps[j], sim.readings[j])
    after = engine.status()
    assert dataclasses.astuple(before) == frozen
    assert after.excluded_ids == ("gyro_3",) and after.last_event.kind == "isolated"
    assert after.states[2] == EXCLUDED and after.exclusions["gyro_3"][1].startswith("isolated")


def test_the_diagnostics_of_an_isolating_epoch_name_each_statistic_by_its_own_test() -> None:
    """At the epoch that excludes a sensor, the per-sensor statistics shown are those the
    epoch was tested with, on the bank before the exclusion: each sensor's 'without it'
    statistic and threshold, and the detection threshold of that bank (it was shifted onto
    the reduced bank's hypotheses before)."""
    cfg = config("dodecahedron6")
    engine = FdiEngine(cfg)
    sim = run_sim(cfg.geometry, [Fault("gyro_3", "bias", 0.5, 20 * SIGMA)], seed=5)
    for j in range(sim.t.size):
        res = engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j])
        if any(ev.kind == "isolated" for ev in res.events):
            break
    assert engine.excluded_ids == ["gyro_3"]
    status = engine.status()
    bank = res.bank
    assert len(bank.active) == 6 and len(engine.bank.active) == 5
    for i, sid in enumerate(cfg.sensor_ids):
        h_i = bank.hypotheses.index((i,))
        stats_i = status.sensor_statistics[i]
        assert stats_i["leave_out_statistic"] == float(res.statistics[h_i]), sid
        assert stats_i["leave_out_threshold"] == float(bank.thresholds[h_i]), sid
    assert status.detection == (float(res.statistics[0]), float(bank.thresholds[0]))
