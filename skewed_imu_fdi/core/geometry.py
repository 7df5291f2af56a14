"""Sensor geometry: the n×3 measurement matrix H of eq. (1) and its validation (what it can
tell apart against simultaneous faults is in `isolability`).

A row h_i of H is the unit input axis of gyro i in the body frame. Everything the FDI can
and cannot do follows from H: A = H (HᵀH)⁻¹ Hᵀ, the share 1 − A_ii of a fault on sensor i
that reaches parity space, and which fault sets the parity space can tell apart.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: an axis whose norm differs from 1 by less than this is renormalised (rounding in a file)
AXIS_RENORMALISE_TOLERANCE = 1e-3
#: smallest singular value of H (unit rows) below which the geometry counts as rank deficient
RANK_TOLERANCE = 1e-6
#: 1 − A_ii below this means faults of sensor i are practically invisible to parity
VISIBILITY_TOLERANCE = 1e-3


class GeometryError(ValueError):
    """A sensor geometry that the FDI cannot work with; the message says why."""


@dataclass(frozen=True)
class Geometry:
    """Sensor ids and unit input axes (rows of H), validated."""

    sensor_ids: tuple[str, ...]
    H: np.ndarray
    warnings: tuple[str, ...] = field(default=(), compare=False)

    @classmethod
    def from_parameters(
        cls, sensor_ids: Sequence[str], sensor_axes: Sequence[float], min_sensors: int = 4
    ) -> Geometry:
        """Build from the contract's `sensor_ids` and flat row-by-row `sensor_axes`."""
        ids = [str(s) for s in sensor_ids]
        n = len(ids)
        if n < min_sensors:
            raise GeometryError(
                f"{n} sensor(s) given, at least {min_sensors} are needed "
                "(3 for a rate, a 4th to detect a fault, a 5th to isolate it)"
            )
        for sid in ids:
            if not sid.strip():
                raise GeometryError("sensor_ids contains an empty id")
            # the outputs list ids separated by spaces and join hypotheses' with '+'
            if any(c.isspace() or c == "+" for c in sid):
                raise GeometryError(f"sensor id {sid!r} contains a space or a '+' (ids are "
                                    "listed space separated and joined with '+' in the "
                                    "outputs)")
        dupes = sorted({s for s in ids if ids.count(s) > 1})
        if dupes:
            raise GeometryError(f"duplicate sensor ids: {', '.join(dupes)}")
        try:
            flat = np.asarray(sensor_axes, dtype=float).ravel()
        except (TypeError, ValueError) as exc:
            raise GeometryError(f"sensor_axes must be numbers: {exc}") from None
        if flat.size != 3 * n:
            raise GeometryError(
                f"sensor_axes has {flat.size} values, expected 3 per sensor = {3 * n} "
                f"for {n} sensor ids"
            )
        if not np.all(np.isfinite(flat)):
            bad = sorted({ids[i // 3] for i in np.flatnonzero(~np.isfinite(flat))})
            raise GeometryError(f"sensor_axes is not finite (NaN or inf) for {', '.join(bad)}")
        H = flat.reshape(n, 3).copy()
        norms = np.linalg.norm(H, axis=1)
        warnings: list[str] = []
        for sid, norm in zip(ids, norms, strict=True):
            if abs(norm - 1.0) > AXIS_RENORMALISE_TOLERANCE:
                raise GeometryError(
                    f"axis of {sid} has length {norm:.6g}, not 1: give unit input axes "
                    f"(tolerance {AXIS_RENORMALISE_TOLERANCE:g})"
                )
            if abs(norm - 1.0) > 1e-9:
                warnings.append(f"axis of {sid} had length {norm:.9f}; renormalised")
        H /= norms[:, None]
        smin = np.linalg.svd(H, compute_uv=False)[-1]
        if smin < RANK_TOLERANCE:
            raise GeometryError(
                f"the sensor axes span fewer than 3 dimensions (smallest singular value "
                f"{smin:.3g}): the body rate is not observable"
            )
        geom = cls(tuple(ids), H, tuple(warnings))
        vis = geom.fault_visibility
        for sid, v in zip(ids, vis, strict=True):
            if v < VISIBILITY_TOLERANCE:
                warnings.append(
                    f"faults of {sid} are invisible to parity (1 - A_ii = {v:.3g}): "
                    "no other sensor measures its axis"
                )
        return cls(tuple(ids), H, tuple(warnings))

    @property
    def n(self) -> int:
        return len(self.sensor_ids)

    @functools.cached_property
    def projection(self) -> np.ndarray:
        """A = H (HᵀH)⁻¹ Hᵀ, the projection onto the range of H (paper, before eq. (14));
        computed once (read-only)."""
        A = projection(self.H)
        A.setflags(write=False)
        return A

    @functools.cached_property
    def fault_visibility(self) -> np.ndarray:
        """1 − A_ii per sensor: the share of a sensor's fault that reaches parity space
        (read-only)."""
        vis = 1.0 - np.diag(self.projection)
        vis.setflags(write=False)
        return vis

    def index(self, sensor_id: str) -> int:
        return self.sensor_ids.index(sensor_id)

    def flat_axes(self) -> list[float]:
        return [float(x) for x in self.H.ravel()]


def projection(H: np.ndarray) -> np.ndarray:
    """A = H (HᵀH)⁻¹ Hᵀ."""
    return H @ np.linalg.solve(H.T @ H, H.T)


def dodecahedron6() -> tuple[list[str], np.ndarray]:
    """Six axes normal to the faces of a dodecahedron: all A_ii = 1/2, eq. (5) holds.

    Every pair of axes is 63.4° apart. The numbering puts sensors 2 and 6 where, as in the
    paper's case (e), GLT's single-fault rule names a healthy sensor (2 or 6, whose DFIs
    have the same expectation) for a double fault on 1 and 4 of similar size.
    """
    alpha = math.atan(2.0) / 2.0  # half the angle between adjacent face normals
    s, c = math.sin(alpha), math.cos(alpha)
    H = np.array(
        [
            [c, s, 0.0],
            [s, 0.0, c],
            [0.0, c, s],
            [c, -s, 0.0],
            [0.0, c, -s],
            [-s, 0.0, c],
        ]
    )
    return [f"gyro_{i + 1}" for i in range(6)], H


def cone5(half_angle_deg: float = 54.7356103172) -> tuple[list[str], np.ndarray]:
    """Five axes evenly spaced on a cone about z (default half angle: the magic angle)."""
    th = math.radians(half_angle_deg)
    rows = [
        [math.sin(th) * math.cos(2 * math.pi * k / 5), math.sin(th) * math.sin(2 * math.pi * k / 5),
         math.cos(th)]
        for k in range(5)
    ]
    return [f"gyro_{i + 1}" for i in range(5)], np.array(rows)
