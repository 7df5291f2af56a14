"""Readings by name → the engine's array, with every way a message can be wrong named.

Shared by `fdi_node` (JointState messages) and `replay` (the same messages from a bag).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class NameMapper:
    """Match a message's ``name[i]``/``velocity[i]`` to the configured sensor order."""

    def __init__(self, sensor_ids: Sequence[str]) -> None:
        self.sensor_ids = tuple(sensor_ids)
        self._index = {s: i for i, s in enumerate(self.sensor_ids)}
        self._cache: dict[tuple[str, ...], tuple[np.ndarray | None, str, str]] = {}

    def _plan(self, names: tuple[str, ...]) -> tuple[np.ndarray | None, str, str]:
        if not names:
            return None, "empty message (no names)", "empty"
        dupes = sorted({s for s in names if names.count(s) > 1})
        if dupes:
            return None, f"duplicated names: {', '.join(dupes)}", "duplicate_names"
        unknown = [s for s in names if s not in self._index]
        if unknown:
            return None, f"unknown names: {', '.join(unknown)}", "unknown_names"
        return np.array([self._index[s] for s in names], dtype=int), "", ""

    def columns(self, names: Sequence[str]) -> np.ndarray | None:
        """The configuration index of each of `names` (what `to_array` puts where), or None
        for names it refuses."""
        return self._cached_plan(names)[0]

    def _cached_plan(self, names: Sequence[str]) -> tuple[np.ndarray | None, str, str]:
        key = tuple(names)
        plan = self._cache.get(key)
        if plan is None:
            plan = self._plan(key)
            if len(self._cache) < 64:
                self._cache[key] = plan
        return plan

    def to_array(
        self, names: Sequence[str], values: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray | None, str, str]:
        """Returns (readings in configuration order with NaN where missing, problem, kind).

        The array is None when the message cannot be used at all; `problem` is a readable
        reason and `kind` a short counter name.
        """
        perm, problem, kind = self._cached_plan(names)
        if perm is None:
            return None, problem, kind
        try:
            v = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return None, "velocities are not numbers", "not_a_number"
        if v.size != perm.size:
            return (
                None,
                f"{perm.size} names but {v.size} velocities",
                "wrong_length",
            )
        m = np.full(len(self.sensor_ids), np.nan)
        m[perm] = v
        return m, "", ""
