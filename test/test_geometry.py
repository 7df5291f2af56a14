"""Geometry: presets, validation errors, isolability report."""

from __future__ import annotations

import numpy as np
import pytest

from skewed_imu_fdi.core.geometry import Geometry, GeometryError, cone5, dodecahedron6
from skewed_imu_fdi.core.isolability import isolability


def test_dodecahedron_is_symmetric_and_six_pairs_at_63_degrees() -> None:
    ids, H = dodecahedron6()
    g = Geometry.from_parameters(ids, H.ravel())
    np.testing.assert_allclose(np.diag(g.projection), 0.5, atol=1e-12)
    cosines = np.abs(H @ H.T)[np.triu_indices(6, 1)]
    np.testing.assert_allclose(np.degrees(np.arccos(cosines)), 63.4349, atol=1e-3)


def test_cone_visibility() -> None:
    ids, H = cone5()
    g = Geometry.from_parameters(ids, H.ravel())
    np.testing.assert_allclose(g.fault_visibility, 0.4, atol=1e-12)


def test_isolability_dodecahedron_reports_double_fault_ambiguity() -> None:
    ids, H = dodecahedron6()
    rep = isolability(Geometry.from_parameters(ids, H.ravel()))
    assert rep.parity_dimension == 3
    assert rep.detectable_faults == 3
    assert rep.isolable_faults_all_magnitudes == 1
    assert rep.isolable_faults_generic == 2
    # every disjoint pair of pairs shares a parity direction in a 3-D parity space
    assert len(rep.ambiguous_pairs) == 45
    assert (("gyro_1", "gyro_4"), ("gyro_2", "gyro_6")) in rep.ambiguous_pairs
    assert "Yang & Shim" in rep.text()


def test_isolability_cone_and_four_sensors() -> None:
    ids, H = cone5()
    rep = isolability(Geometry.from_parameters(ids, H.ravel()))
    assert (rep.detectable_faults, rep.isolable_faults_generic) == (2, 1)
    rep4 = isolability(Geometry.from_parameters(ids[:4], H[:4].ravel()))
    assert (rep4.detectable_faults, rep4.isolable_faults_generic) == (1, 0)
    assert any("not isolated" in n for n in rep4.notes)


def test_seven_sensors_isolate_two_for_every_magnitude() -> None:
    rng = np.random.default_rng(7)
    H = rng.normal(size=(7, 3))
    H /= np.linalg.norm(H, axis=1)[:, None]
    rep = isolability(Geometry.from_parameters([f"g{i}" for i in range(7)], H.ravel()))
    assert rep.isolable_faults_all_magnitudes == 2
    assert rep.ambiguous_pairs == ()


@pytest.mark.parametrize(
    ("ids", "axes", "message"),
    [
        (["a", "b", "c"], [1, 0, 0, 0, 1, 0, 0, 0, 1], "at least 4"),
        (["a", "b", "a", "d"], [1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0], "duplicate sensor ids: a"),
        (["a", "b", "c", "d"], [1, 0, 0, 0, 1, 0, 0, 0, 1], "expected 3 per sensor = 12"),
        (["a", "b", "c", "d"], [1, 0, 0, 0, 1, 0, 0, 0, 2, 1, 0, 0], "axis of c has length 2"),
        (["a", "b", "c", "d"], [1, 0, 0, 0, 1, 0, 0, float("nan"), 1, 1, 0, 0], "NaN or inf"),
        (["a", "b", "c", "d"], [1, 0, 0, 0, 1, 0, 1, 0, 0, 0, 1, 0], "fewer than 3 dimensions"),
        (["a", "", "c", "d"], [1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0], "empty id"),
        (["a", "gyro 2", "c", "d"], [1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0], "'gyro 2' contains"),
        (["a", "b+c", "c", "d"], [1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0], "'b\\+c' contains"),
    ],
)
def test_bad_geometry_gives_a_clear_error(ids: list[str], axes: list[float], message: str) -> None:
    with pytest.raises(GeometryError, match=message):
        Geometry.from_parameters(ids, axes)


def test_nearly_unit_axes_are_renormalised_with_a_warning() -> None:
    ids, H = dodecahedron6()
    H = H.copy()
    H[2] *= 1.0004
    g = Geometry.from_parameters(ids, H.ravel())
    np.testing.assert_allclose(np.linalg.norm(g.H, axis=1), 1.0, atol=1e-15)
    assert any("gyro_3" in w and "renormalised" in w for w in g.warnings)


def test_invisible_sensor_is_warned() -> None:
    # only sensor a measures x: its faults cannot reach parity space
    s = np.sqrt(0.5)
    H = np.array([[1, 0, 0], [0, 1, 0], [0, s, s], [0, 0, 1], [0, 0, 1.0]])
    g = Geometry.from_parameters(["a", "b", "c", "d", "e"], H.ravel())
    assert g.fault_visibility[0] < 1e-12
    assert any(w.startswith("faults of a are invisible") for w in g.warnings)
