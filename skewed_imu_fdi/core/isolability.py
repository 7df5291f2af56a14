"""What a geometry can do against simultaneous faults: detectability and isolability of
fault sets from the columns of the parity matrix (DESIGN.md, 'Geometry checks')."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .geometry import VISIBILITY_TOLERANCE, Geometry
from .parity import potter


@dataclass(frozen=True)
class IsolabilityReport:
    """What a geometry can do against simultaneous faults (DESIGN.md, 'Geometry checks')."""

    sensor_ids: tuple[str, ...]
    fault_visibility: tuple[float, ...]
    parity_dimension: int
    detectable_faults: int
    isolable_faults_all_magnitudes: int
    isolable_faults_generic: int
    ambiguous_pairs: tuple[tuple[tuple[str, str], tuple[str, str]], ...]
    notes: tuple[str, ...]

    def text(self) -> str:
        lines = [
            f"{len(self.sensor_ids)} sensors, parity space of dimension {self.parity_dimension}",
            "fault visibility 1 - A_ii: "
            + ", ".join(
                f"{s}={v:.3f}" for s, v in zip(self.sensor_ids, self.fault_visibility, strict=True)
            ),
            f"simultaneous faults detectable: up to {self.detectable_faults}",
            f"simultaneous faults isolable for every magnitude: up to "
            f"{self.isolable_faults_all_magnitudes}",
            f"simultaneous faults isolable for most magnitudes: up to "
            f"{self.isolable_faults_generic}",
        ]
        lines += self.notes
        return "\n".join(lines)


def _column_rank(V: np.ndarray, cols: Sequence[int], tol: float = 1e-9) -> int:
    if not cols:
        return 0
    return int(np.linalg.matrix_rank(V[:, list(cols)], tol=tol))


def isolability(geometry: Geometry) -> IsolabilityReport:
    """Detectability and isolability of fault sets from the columns of the parity matrix.

    A fault set S is detectable for every magnitude iff the parity columns V[:, S] are
    independent; sets S and S' are told apart for every magnitude iff V[:, S ∪ S'] are.
    A hypothesis test exists for S only while n − |S| − 3 ≥ 1.
    """
    n = geometry.n
    V = potter(geometry.H)
    r = n - 3
    ids = geometry.sensor_ids
    detectable = 0
    for size in range(1, r + 1):
        if all(_column_rank(V, c) == size for c in itertools.combinations(range(n), size)):
            detectable = size
        else:
            break
    iso_all = 0
    for size in range(1, r + 1):
        ok = True
        for s1 in itertools.combinations(range(n), size):
            for s2 in itertools.combinations(range(n), size):
                if s1 >= s2:
                    continue
                union = sorted(set(s1) | set(s2))
                if _column_rank(V, union) < len(union):
                    ok = False
                    break
            if not ok:
                break
        if not ok:
            break
        iso_all = size
    iso_generic = max(0, min(n - 4, detectable))
    notes: list[str] = []
    ambiguous: list[tuple[tuple[str, str], tuple[str, str]]] = []
    if n - 4 >= 2 and iso_all < 2:
        for p1, p2 in itertools.combinations(itertools.combinations(range(n), 2), 2):
            if set(p1) & set(p2):
                continue
            union = sorted(set(p1) | set(p2))
            if _column_rank(V, union) < 4:
                ambiguous.append(((ids[p1[0]], ids[p1[1]]), (ids[p2[0]], ids[p2[1]])))
        if ambiguous:
            notes.append(
                f"double faults: {len(ambiguous)} pairs of disjoint sensor pairs share a parity "
                "direction, so for some magnitude ratios two pairs explain the same parity "
                "vector (Yang & Shim 2009); the FDI reports 'ambiguous' there"
            )
    if n == 5:
        notes.append(
            "double faults: detected, never isolated (a pair leaves no parity relation); "
            "for some magnitude ratios they mimic a single fault of a third sensor"
        )
    if n == 4:
        notes.append("single faults: detected, not isolated")
    vis = geometry.fault_visibility
    for sid, v in zip(ids, vis, strict=True):
        if v < VISIBILITY_TOLERANCE:
            notes.append(f"{sid}: faults invisible to parity (1 - A_ii = {v:.3g})")
    return IsolabilityReport(
        sensor_ids=ids,
        fault_visibility=tuple(float(v) for v in vis),
        parity_dimension=r,
        detectable_faults=detectable,
        isolable_faults_all_magnitudes=iso_all,
        isolable_faults_generic=iso_generic,
        ambiguous_pairs=tuple(ambiguous),
        notes=tuple(notes),
    )
