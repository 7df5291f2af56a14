"""Sensor and fault model (eq. (16)), scenarios from parameter files, real IMU motion."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helpers import SIGMA, geometry_params
from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.geometry import Geometry, dodecahedron6
from skewed_imu_fdi.core.parity import perpendicular_frames
from skewed_imu_fdi.sim.scenario import Scenario
from skewed_imu_fdi.sim.sensor_model import (
    Fault,
    Motion,
    SensorErrors,
    effective_axes,
    simulate,
)

REPO = Path(__file__).resolve().parents[1]


def _geometry() -> Geometry:
    p = geometry_params("dodecahedron6")
    return Geometry.from_parameters(p["sensor_ids"], p["sensor_axes"])


def test_effective_axes_follow_eq_16() -> None:
    g = _geometry()
    err = SensorErrors.draw(6, np.random.default_rng(1), 3e-3, 1e-3, 0.0)
    U = perpendicular_frames(g.H)
    np.testing.assert_allclose(np.einsum("ijk,ik->ij", U, g.H), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(U, axis=2), 1.0)
    He = effective_axes(g.H, err)
    for i in range(6):
        want = (1 + err.scale_factor[i]) * (g.H[i] + err.misalignment[i] @ U[i])
        np.testing.assert_allclose(He[i], want)


def test_readings_are_the_model_plus_white_noise() -> None:
    g = _geometry()
    err = SensorErrors.draw(6, np.random.default_rng(2), 3e-3, 1e-3, 1e-6)
    motion = Motion("sinusoid", amplitude=(1.0, 0.5, 0.2), frequency=(0.5, 0.2, 0.1))
    sim = simulate(g, rate_hz=100, duration=50, noise_stddev=SIGMA, errors=err, motion=motion,
                   rng=np.random.default_rng(3))
    resid = sim.readings - sim.truth @ effective_axes(g.H, err).T - err.bias
    assert resid.std() == pytest.approx(SIGMA, rel=0.02)
    assert abs(resid.mean()) < 5 * SIGMA / np.sqrt(resid.size)


@pytest.mark.parametrize(
    ("kind", "magnitude"),
    [("bias", 5e-6), ("ramp", 2e-6), ("stuck", 0.0), ("noise", 5e-6), ("intermittent", 1e-4),
     ("scale", 0.01)],
)
def test_each_fault_kind_changes_only_its_sensor_while_on(kind: str, magnitude: float) -> None:
    g = _geometry()
    motion = Motion("sinusoid", amplitude=(1.0, 0.5, 0.2), frequency=(0.5, 0.2, 0.1))
    kw = dict(rate_hz=100, duration=4, noise_stddev=SIGMA, errors=SensorErrors.none(6),
              motion=motion)
    clean = simulate(g, rng=np.random.default_rng(4), **kw)
    faulty = simulate(g, faults=[Fault("gyro_2", kind, 1.0, magnitude, end=3.0, duty=0.3)],
                      rng=np.random.default_rng(4), **kw)
    d = faulty.readings - clean.readings
    np.testing.assert_array_equal(np.delete(d, 1, axis=1), 0.0)
    before, during, after = sim_slices(clean.t)
    assert np.all(d[before, 1] == 0) and np.all(d[after, 1] == 0)
    assert np.any(d[during, 1] != 0)
    assert faulty.faulty[during, 1].all() and not faulty.faulty[before, 1].any()
    if kind == "stuck":
        assert np.unique(faulty.readings[during, 1]).size == 1
    if kind == "ramp":
        np.testing.assert_allclose(d[during, 1], magnitude * (clean.t[during] - 1.0), atol=1e-18)


def sim_slices(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return t < 1.0, (t >= 1.0) & (t < 3.0), t >= 3.0


def test_motion_from_a_real_imu_recording(real_bags: Path) -> None:
    from skewed_imu_fdi.io.bags import read_imu_angular_velocity

    bag = real_bags / "ros1_imu" / "sparkfun_razor.bag"
    t, w = read_imu_angular_velocity(bag)
    assert t.size == 2144 and np.all(np.isfinite(w))
    motion = Motion("recording", recording=(t, w))
    ts = np.arange(0, 30, 0.005)  # resampled to 200 Hz
    wr = motion.rate(ts)
    # linear interpolation of the recording (Earth rate on top)
    j = 500
    tt = ts[j]
    k = np.searchsorted(t - t[0], tt)
    lo, hi = (t - t[0])[k - 1], (t - t[0])[k]
    expected = w[k - 1] + (w[k] - w[k - 1]) * (tt - lo) / (hi - lo)
    np.testing.assert_allclose(wr[j], expected, atol=1e-4)
    assert np.abs(wr).max() > 5.0  # hand-held motion: several rad/s


def test_scenario_file_with_a_recording_motion(tmp_path: Path, real_bags: Path) -> None:
    bag = real_bags / "ros1_imu" / "sparkfun_razor.bag"
    params = {**geometry_params("cone5"), "noise_stddev": 1e-4, "motion": "recording",
              "motion_bag": str(bag), "duration": 2.0, "rate_hz": 100.0}
    sc, warnings = Scenario.from_parameters(params)
    assert warnings == []
    sim = sc.run()
    assert sim.readings.shape == (200, 5)
    assert np.abs(sim.truth).max() > 0.1


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ({"fault_sensors": ["gyro_1"], "fault_kinds": ["bias"], "fault_starts": [1.0]},
         "'fault_magnitudes' has 0 entries"),
        ({"fault_sensors": ["gyro_9"], "fault_kinds": ["bias"], "fault_starts": [1.0],
          "fault_magnitudes": [1.0]}, "not in sensor_ids"),
        ({"fault_sensors": ["gyro_1"], "fault_kinds": ["melt"], "fault_starts": [1.0],
          "fault_magnitudes": [1.0]}, "fault kind 'melt' unknown"),
        ({"motion": "recording"}, "needs parameter 'motion_bag'"),
        ({"motion": "recording", "motion_bag": "/nonexistent.bag"}, "motion_bag: bag not found"),
        ({"motion_amplitude": [1.0, 2.0]}, "needs 3 values"),
        ({"rate_hz": -5.0}, "'rate_hz' is -5.0"),
    ],
)
def test_bad_scenarios(override: dict, needle: str) -> None:
    params = {**geometry_params("cone5"), "noise_stddev": 1e-4, **override}
    with pytest.raises(ConfigError, match=needle):
        Scenario.from_parameters(params)


def test_scenario_is_seeded() -> None:
    params = {**geometry_params("cone5"), "noise_stddev": 1e-4, "bias_stddev": 1e-5,
              "seed": 5, "duration": 1.0}
    a, _ = Scenario.from_parameters(params)
    b, _ = Scenario.from_parameters(params)
    np.testing.assert_array_equal(a.run().readings, b.run().readings)
    c, _ = Scenario.from_parameters({**params, "seed": 6})
    assert not np.array_equal(a.run().readings, c.run().readings)


def test_real_bags_are_the_unmodified_recordings(real_bags: Path) -> None:
    """bags/real holds the recordings byte for byte (SHA256SUMS), and the same bytes as the
    project's shared/real_bags where that folder is beside the repository."""
    import hashlib

    from conftest import find_shared_dir

    sums = (real_bags / "SHA256SUMS").read_text().split("\n")
    listed = [line.split(maxsplit=1) for line in sums if line.strip()]
    assert len(listed) == 6
    shared = find_shared_dir()
    for digest, name in listed:
        data = (real_bags / name).read_bytes()
        assert hashlib.sha256(data).hexdigest() == digest, name
        if shared is not None:
            assert (shared / "real_bags" / name).read_bytes() == data, name


def test_the_ardrone_recording_starts_still_then_flies(real_bags: Path) -> None:
    from skewed_imu_fdi.io.bags import read_imu_angular_velocity

    t, w = read_imu_angular_velocity(real_bags / "ros1_imu" / "ardrone_imu.bag")
    assert t.size == 4308 and np.all(np.isfinite(w))
    rel = t - t[0]
    speed = np.linalg.norm(w, axis=1)
    assert speed[rel < 5.0].max() < 0.05  # still on the ground for the first seconds
    assert speed.max() > 5.0  # the flip


def test_motion_start_keeps_the_array_still_first() -> None:
    motion = Motion("sinusoid", amplitude=(1.0, 0.5, 0.2), frequency=(0.5, 0.5, 0.5),
                    phase=(1.0, 1.0, 1.0), start=3.0)
    moving = Motion("sinusoid", amplitude=(1.0, 0.5, 0.2), frequency=(0.5, 0.5, 0.5),
                    phase=(1.0, 1.0, 1.0))
    t = np.arange(0.0, 6.0, 0.01)
    w = motion.rate(t)
    still = Motion("static").rate(t)
    np.testing.assert_array_equal(w[t < 3.0], still[t < 3.0])
    # after the still start the motion runs from its own time 0
    np.testing.assert_allclose(w[t >= 3.0], moving.rate(t[t >= 3.0] - 3.0), atol=1e-15)


def test_bias_random_walk_grows_with_the_square_root_of_time() -> None:
    ids, H = dodecahedron6()
    geom = Geometry.from_parameters(ids, H.ravel())
    q, rate = 2e-6, 100.0
    runs = []
    for seed in range(40):
        sim = simulate(geom, rate_hz=rate, duration=100.0, noise_stddev=1e-12,
                       errors=SensorErrors.none(6), motion=Motion("static"),
                       rng=np.random.default_rng(seed), bias_random_walk=q)
        runs.append(sim.readings - sim.truth @ geom.H.T)
    drift = np.array(runs)  # runs × epochs × sensors
    # variance at t is q² t: after 100 s the spread is q·10, within sampling error
    spread = drift[:, -1, :].std()
    assert 0.8 * q * 10 < spread < 1.2 * q * 10
    assert abs(drift[:, 0, :]).max() < 1e-10  # it starts at the drawn bias (here none)
    # and without a walk the readings are bit for bit the constant-bias model's
    a = simulate(geom, rate_hz=rate, duration=1.0, noise_stddev=1e-5, errors=SensorErrors.none(6),
                 motion=Motion("static"), rng=np.random.default_rng(1))
    b = simulate(geom, rate_hz=rate, duration=1.0, noise_stddev=1e-5, errors=SensorErrors.none(6),
                 motion=Motion("static"), rng=np.random.default_rng(1), bias_random_walk=0.0)
    np.testing.assert_array_equal(a.readings, b.readings)


def test_scenario_parameters_for_a_still_start_and_drift() -> None:
    """simulate and simulator_node take motion_start, motion_axis_starts and the shared
    bias_random_walk from a parameter file."""
    from skewed_imu_fdi.nodes.simulator_node import SimulatorNode  # noqa: F401 (importable)
    from skewed_imu_fdi.sim.scenario import SCENARIO_PARAMETERS

    names = {s.name for s in SCENARIO_PARAMETERS}
    assert {"motion_start", "motion_axis_starts"} <= names
    params = {**geometry_params("dodecahedron6"), "noise_stddev": 1e-9, "motion": "sinusoid",
              "motion_amplitude": [0.5, 0.3, 0.2], "motion_frequency": [0.3, 0.3, 0.3],
              "motion_phase": [1.0, 1.0, 1.0], "motion_start": 2.0,
              "motion_axis_starts": [0.0, 1.0, 1.0], "bias_random_walk": 1e-4,
              "duration": 5.0, "rate_hz": 100.0}
    sc, warnings = Scenario.from_parameters(params)
    assert warnings == [] and sc.bias_random_walk == 1e-4
    sim = sc.run()
    t = sim.t
    assert np.abs(sim.truth[t < 2.0]).max() < 1e-4  # still: the Earth rate only
    moving = (t >= 2.0) & (t < 3.0)
    assert np.abs(sim.truth[moving, 0]).max() > 0.3  # x turns from the motion's start
    assert np.abs(sim.truth[moving, 1:]).max() < 1e-4  # y and z one second later
    assert np.abs(sim.truth[t > 3.5, 1:]).max() > 0.1
    drift = sim.readings - sim.truth @ sc.geometry.H.T
    assert np.abs(drift[-1]).max() > 1e-5  # the biases walked (1e-4 /sqrt(s) over 5 s)
