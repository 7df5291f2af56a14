"""The mounting check of an IMU array: a wrong orientation is a configuration error naming
the IMU and the likely cause, within the check's half second; right ones pass; a still
array passes saying that it shows nothing; roll-pitch-yaw mountings equal quaternions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.imu_array import ImuArrayGeometry, rotation, rpy_quaternion
from skewed_imu_fdi.core.mounting import CHECK_SECONDS, MountingCheck, MountingGate

NAMES = ["front", "left", "right"]
Q = np.array([[0.0, 0.0, 0.0, 1.0],
              [0.3535533905932738, 0.3535533905932738, 0.1464466094067262, 0.8535533905932737],
              [-0.2705980500730985, 0.6532814824381882, 0.2705980500730985,
               0.6532814824381883]])
SIGMA = 1e-3
RATE = 200.0


def readings(seed: int = 0, still: bool = False, seconds: float = 1.0
             ) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (ns) and each IMU's readings in its own frame (N × 9) of a maneuver."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * RATE)) / RATE
    w = np.stack([0.4 * np.sin(2.1 * t), 0.3 * np.cos(1.3 * t), 0.2 + 0.1 * t], axis=1)
    if still:
        w = np.tile([7e-5, 0.0, -2e-5], (t.size, 1))
    Y = np.concatenate([w @ rotation(q) for q in Q], axis=1)  # y_i = R_iᵀ ω
    return (t * 1e9).astype(np.int64) + 10**18, Y + rng.normal(scale=SIGMA, size=Y.shape)


def verdict(quaternions: np.ndarray, Y: np.ndarray, stamps: np.ndarray, sigma: float = SIGMA):
    check = MountingCheck(NAMES, quaternions, sigma)
    for s, y in zip(stamps, Y, strict=True):
        v = check.add(int(s), y)
        if v is not None:
            assert (s - stamps[0]) / 1e9 <= CHECK_SECONDS + 1e-9
            return v
    raise AssertionError("no verdict")


@pytest.mark.parametrize("sigma", [SIGMA, 0.0])  # the noise given, or taken from the others
def test_right_mountings_agree(sigma: float) -> None:
    stamps, Y = readings()
    v = verdict(Q, Y, stamps, sigma)
    assert not v.error and v.imu is None and "agree" in v.message


def test_a_quaternion_in_w_first_order_names_the_imu_and_the_order() -> None:
    stamps, Y = readings(1)
    q = Q.copy()
    q[1] = Q[1][[3, 0, 1, 2]]  # left written w, x, y, z
    v = verdict(q, Y, stamps)
    assert v.error and v.imu == 1 and v.message.startswith("left is mounted otherwise")
    assert "w, x, y, z order" in v.message and v.disagreement > 10 * v.noise


def test_a_reversed_axis_names_the_axis() -> None:
    stamps, Y = readings(2)
    Y[:, 3 + 1] *= -1.0  # left's y channel with the wrong sign
    v = verdict(Q, Y, stamps)
    assert v.error and v.imu == 1 and "its y axis looks reversed" in v.message


def test_an_inverted_quaternion_and_another_orientation_are_told_apart() -> None:
    stamps, Y = readings(3)
    q = Q.copy()
    q[2, :3] *= -1.0
    v = verdict(q, Y, stamps)
    assert v.imu == 2 and "inverted" in v.message
    q = Q.copy()
    q[0] = rpy_quaternion(0.0, 0.0, math.radians(30.0))  # front stated 30° off in yaw
    v = verdict(q, Y, stamps)
    assert v.imu == 0 and "30° from the stated one" in v.message


def test_a_still_array_passes_and_says_it_shows_nothing() -> None:
    stamps, Y = readings(4, still=True)
    q = Q.copy()
    q[1] = Q[1][[3, 0, 1, 2]]
    v = verdict(q, Y, stamps)
    assert not v.error and "nearly still" in v.message


def test_the_gate_holds_the_check_then_releases_or_withholds_everything() -> None:
    stamps, Y = readings(5)
    gate = MountingGate(MountingCheck(NAMES, Q, SIGMA))
    out = [gate.push(int(s), y) for s, y in zip(stamps, Y, strict=True)]
    first = next(i for i, o in enumerate(out) if o)
    assert all(not o for o in out[:first]) and len(out[first]) == first + 1
    assert [s for o in out for s, _ in o] == [int(s) for s in stamps]
    Y[:, 6] *= -1.0  # right's x reversed: a configuration error, nothing goes out
    gate = MountingGate(MountingCheck(NAMES, Q, SIGMA))
    assert all(gate.push(int(s), y) == [] for s, y in zip(stamps, Y, strict=True))
    assert gate.verdict.error and gate.verdict.imu == 2 and gate.flush() == []


def test_a_short_input_is_released_by_flush() -> None:
    stamps, Y = readings(6, seconds=0.1)
    gate = MountingGate(MountingCheck(NAMES, Q, SIGMA))
    assert all(gate.push(int(s), y) == [] for s, y in zip(stamps, Y, strict=True))
    assert len(gate.flush()) == len(stamps) and gate.verdict is not None


def test_rpy_and_wxyz_mountings_give_the_quaternions_geometry() -> None:
    ref = ImuArrayGeometry.from_parameters(NAMES, Q.ravel())
    wxyz = ImuArrayGeometry.from_parameters(NAMES, Q[:, [3, 0, 1, 2]].ravel(),
                                            "quaternion_wxyz")
    np.testing.assert_allclose(wxyz.H, ref.H, atol=1e-12)
    rng = np.random.default_rng(7)
    angles = rng.uniform(-math.pi, math.pi, size=(3, 3))
    quats = []
    for r, p, y in angles:  # URDF: fixed axes x, then y, then z, R = Rz(y) Ry(p) Rx(r)
        c, s_ = math.cos, math.sin
        Rx = np.array([[1, 0, 0], [0, c(r), -s_(r)], [0, s_(r), c(r)]])
        Ry = np.array([[c(p), 0, s_(p)], [0, 1, 0], [-s_(p), 0, c(p)]])
        Rz = np.array([[c(y), -s_(y), 0], [s_(y), c(y), 0], [0, 0, 1]])
        q = rpy_quaternion(r, p, y)
        np.testing.assert_allclose(rotation(q), Rz @ Ry @ Rx, atol=1e-12)
        quats.append(q)
    geo = ImuArrayGeometry.from_parameters(NAMES, angles.ravel(), "rpy")
    np.testing.assert_allclose(geo.H, ImuArrayGeometry.from_parameters(
        NAMES, np.ravel(quats)).H, atol=1e-12)
    with pytest.raises(ConfigError, match="3 per IMU are needed"):
        ImuArrayGeometry.from_parameters(NAMES, Q.ravel(), "rpy")
    with pytest.raises(ConfigError, match="expected one of"):
        ImuArrayGeometry.from_parameters(NAMES, Q.ravel(), "euler")
