"""What a geometry can do against simultaneous faults: detectability and isolability of
fault sets from the columns of the parity matrix (DESIGN.md, 'Geometry checks')."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .geometry import VISIBILITY_TOLERANCE, Geometry
from .parity import optimal_robust, potter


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
    #: per sensor, the smallest sine between its parity column and the span of a pair of
    #: other sensors' columns (`pair_separation`); () where a pair leaves no parity relation
    pair_separation: tuple[float, ...] = ()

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
        if self.pair_separation:
            lines.append(separation_text(self.sensor_ids, self.pair_separation))
        lines += self.notes
        return "\n".join(lines)


def pair_separation(V: np.ndarray) -> tuple[float, ...]:
    """Per sensor i, min over pairs {j, k} ∌ i of sin∠(v_i, span(v_j, v_k)), the columns of
    the parity matrix V: with pairs in scope, a single fault on i is isolated only once every
    pair without i is rejected, whose test sees (1 − A_ii) sin² of it, so the isolation
    delay grows as 1 / sin². () where pairs leave no parity relation (n − 3 < 3)."""
    r, n = V.shape
    if r < 3:
        return ()
    norms = np.linalg.norm(V, axis=0)
    pairs = np.array(list(itertools.combinations(range(n), 2)))
    Q, _ = np.linalg.qr(np.stack([V[:, pairs[:, 0]], V[:, pairs[:, 1]]], axis=2).transpose(1, 0, 2))
    rest = V[None] - Q @ (np.transpose(Q, (0, 2, 1)) @ V[None])  # pairs × r × n
    with np.errstate(divide="ignore", invalid="ignore"):
        sin = np.linalg.norm(rest, axis=1) / norms  # pairs × n
    sin[np.arange(len(pairs)), pairs[:, 0]] = np.inf  # a pair does not explain its own
    sin[np.arange(len(pairs)), pairs[:, 1]] = np.inf
    worst = np.min(np.nan_to_num(sin, nan=0.0), axis=0)
    return tuple(float(min(w, 1.0)) for w in worst)


#: two parity columns (or axes) whose angle has a sine below this read as one direction
TWIN_SINE = 1e-6


def _parallel(M: np.ndarray) -> list[tuple[int, int, float]]:
    """Pairs (i, j, cos) of the columns of M that are parallel (cos 1) or antiparallel
    (cos −1), zero columns left out."""
    norms = np.linalg.norm(M, axis=0)
    keep = norms > 0.0
    U = np.zeros_like(M, dtype=float)
    U[:, keep] = M[:, keep] / norms[keep]
    G = U.T @ U
    i, j = np.nonzero(np.triu(1.0 - G * G < TWIN_SINE**2, k=1) & keep[:, None] & keep[None])
    return [(int(a), int(b), float(np.sign(G[a, b]))) for a, b in zip(i, j, strict=True)]


def twin_columns(V: np.ndarray) -> list[tuple[int, int, float]]:
    """Sensors whose parity columns are parallel or antiparallel: a fault on either gives
    the same parity vector up to its size, so none of them can be isolated (two gyros on
    one axis and nothing else there: each one's fault reads as the other's)."""
    return _parallel(V)


def isolable_faults(V: np.ndarray) -> int:
    """How many simultaneous faults the parity columns V isolate for most magnitudes, up to
    the two the redundancy modes name: r − 1 for r directions, and none while two columns
    are (anti)parallel."""
    r = V.shape[0]
    if r < 2 or twin_columns(V):
        return 0
    return min(r - 1, 2)


def separation_text(ids: Sequence[str], sep: Sequence[float]) -> str:
    """One line: the worst separation and whose, what it costs (DESIGN: the price)."""
    worst = int(np.argmin(sep))
    cost = ("its faults cannot be isolated" if sep[worst] < TWIN_SINE else
            f"its faults take about {1.0 / sep[worst] ** 2:.3g} times as many samples to "
            "isolate as one orthogonal to every pair")
    return (f"isolation: a single fault waits until every pair without its sensor is "
            f"rejected; the worst separation of a sensor's parity column from the span of "
            f"a pair without it is sin = {sep[worst]:.3g} ({ids[worst]}): {cost}")


def twin_warning(geometry: Geometry) -> tuple[str, ...]:
    """The start-up warning for sensors whose parity columns are (anti)parallel."""
    if geometry.n < 5:
        return ()
    twins = twin_columns(potter(geometry.H))
    if not twins:
        return ()
    ids = geometry.sensor_ids
    return ("geometry: " + ", ".join(f"{ids[i]}/{ids[j]}" for i, j, _ in twins)
            + " have parallel parity columns (a fault on either reads the same): their "
            "faults are detected, never isolated, and the redundancy mode says so",)


def _column_rank(V: np.ndarray, cols: Sequence[int], tol: float = 1e-9) -> int:
    if not cols:
        return 0
    return int(np.linalg.matrix_rank(V[:, list(cols)], tol=tol))


def _reduced_notes(V: np.ndarray, ids: Sequence[str], full: int, iso_generic: int
                   ) -> list[str]:
    """What testing only the r = len(V) kept directions costs (parity_dimensions)."""
    r, n = V.shape
    notes = [f"parity_dimensions {r}: {r} of the {full} parity directions tested (the most "
             f"robust); with all of them up to {max(0, min(full - 1, n - 4))} simultaneous "
             f"faults are isolable for most magnitudes, with these up to {iso_generic}"]
    share = np.sum(V * V, axis=0)
    notes.append("fault visibility within the directions kept (of 1 - A_ii): " + ", ".join(
        f"{sid}={v:.3f}" for sid, v in zip(ids, share, strict=True)))
    missed = [ids[j] for j in range(n) if share[j] < VISIBILITY_TOLERANCE]
    if missed:
        notes.append("faults invisible to the directions kept: " + ", ".join(missed))
    twins = [f"{ids[i]}/{ids[j]}" for i, j in itertools.combinations(range(n), 2)
             if ids[i] not in missed and ids[j] not in missed and _column_rank(V, (i, j)) < 2]
    if twins:
        notes.append("single faults the directions kept cannot tell apart (one parity "
                     "direction each): " + ", ".join(twins))
    return notes


def _parallel_notes(geometry: Geometry, V: np.ndarray) -> list[str]:
    """The (anti)parallel axes, and the sensors whose parity columns are (anti)parallel."""
    ids = geometry.sensor_ids
    notes = [f"{ids[i]}/{ids[j]}: {'parallel' if c > 0 else 'antiparallel'} axes"
             for i, j, c in _parallel(geometry.H.T)]
    twins = twin_columns(V)
    if twins:
        notes.append("single faults the array cannot tell apart (parallel parity columns: a "
                     "fault on either reads the same), detected, never isolated: "
                     + ", ".join(f"{ids[i]}/{ids[j]}" for i, j, _ in twins))
    return notes


def isolability(geometry: Geometry, parity_dimensions: int = 0,
                uncertainty: np.ndarray | None = None) -> IsolabilityReport:
    """Detectability and isolability of fault sets from the columns of the parity matrix.

    A fault set S is detectable for every magnitude iff the parity columns V[:, S] are
    independent; sets S and S' are told apart for every magnitude iff V[:, S ∪ S'] are.
    A hypothesis test exists for S only while m − |S| ≥ 1, m the parity directions tested:
    n − 3, or `parity_dimensions` of them, the most robust to the sensor-error covariance
    `uncertainty` (eqs. (6)–(7)); each direction left out costs one simultaneous fault
    that can be isolated.
    """
    n = geometry.n
    full = n - 3
    V = optimal_robust(geometry.H, uncertainty=uncertainty)[:parity_dimensions] \
        if 0 < parity_dimensions < full else potter(geometry.H)
    r = V.shape[0]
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
    # a single fault is isolated only if no two sensors share a parity direction
    iso_generic = max(0, min(r - 1, detectable)) if iso_all >= 1 else 0
    notes = _reduced_notes(V, ids, full, iso_generic) if r < full else []
    ambiguous: list[tuple[tuple[str, str], tuple[str, str]]] = []
    if r - 1 >= 2 and iso_all < 2:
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
    if r == 2:
        notes.append(
            "double faults: detected, never isolated (a pair leaves no parity relation); "
            "for some magnitude ratios they mimic a single fault of a third sensor"
        )
    if r == 1:
        notes.append("single faults: detected, not isolated")
    notes += _parallel_notes(geometry, V)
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
        pair_separation=pair_separation(V),
    )
