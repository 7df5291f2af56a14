"""What the Monte Carlo harnesses share: the arrays they run on and their seeds."""

from __future__ import annotations

import zlib
from collections.abc import Callable

import numpy as np

from ..core.geometry import Geometry, cone5, dodecahedron6

SEED = 20240606  # the campaign's root seed


def random7() -> tuple[list[str], np.ndarray]:
    """Seven seeded random unit axes (the first draw of SeedSequence([7, 7, 0]))."""
    rng = np.random.default_rng(np.random.SeedSequence([7, 7, 0]))
    H = rng.normal(size=(7, 3))
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    return [f"gyro_{i + 1}" for i in range(7)], H


GEOMETRIES: dict[str, Callable[[], tuple[list[str], np.ndarray]]] = {
    "dodecahedron6": dodecahedron6, "cone5": cone5, "random7": random7,
}


def build_geometry(name: str) -> Geometry:
    ids, H = GEOMETRIES[name]()
    return Geometry.from_parameters(ids, H.ravel())


def seed_sequence(*parts: object) -> np.random.SeedSequence:
    """A SeedSequence from case parameters (stable across runs and machines)."""
    words = [zlib.crc32(str(p).encode()) for p in parts]
    return np.random.SeedSequence([SEED, *words])
