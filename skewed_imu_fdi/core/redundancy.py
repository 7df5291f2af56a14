"""Redundancy management: which sensors are active, the parity design and the rate solver
of that set, each sensor's state and the log of exclusions (section 5: after an isolation
the parity design is recomputed for the sensors left)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy import special

from .decision import HypothesisBank
from .fdi_config import FdiConfig
from .reconfiguration import LeastSquaresRate, redundancy_mode
from .results import EXCLUDED, HEALTHY, SUSPECT

#: how long a readmitted sensor's bias estimate is watched, windows (`Redundancy.readmit`)
PROBATION_WINDOWS = 20


class Design(NamedTuple):
    """What one active set is tested and reconfigured with (built once per set)."""

    bank: HypothesisBank
    rate_solver: LeastSquaresRate
    #: the χ² the filter's updates count as suspicious at, on the detection rows
    suspicion: float
    #: parity_dimensions keeps fewer directions than the filter learns from: that χ² over
    #: the whole space (None: the bank tests the whole space already)
    whole_suspicion: float | None


class Redundancy:
    """The active set of sensors and what follows from it.

    Attributes
    ----------
    active : tuple of int
        The sensors tested and used for the rate, in configuration order.
    design : Design
        The active set's hypothesis bank, rate solver and suspicion thresholds.
    bank : HypothesisBank
        The design's bank.
    dof0 : int
        Its detection test's degrees of freedom.
    mode : str
        The redundancy mode of the active set (`reconfiguration.redundancy_mode`).
    states : tuple of str
        Each sensor's state: healthy, suspect or excluded.
    excluded : list of int
        The excluded sensors, sorted.
    exclusion_log : list of (int, tuple of str, str)
        (sample, sensor ids, reason) of every exclusion and readmission.
    probation : dict of int to int
        Readmitted sensors whose bias estimate is watched, to the sample it ends at.
    """

    def __init__(self, config: FdiConfig, alpha_split: float) -> None:
        self._config = config
        self._alpha_split = alpha_split
        self._designs: dict[tuple[int, ...], Design] = {}
        self.states: tuple[str, ...] = (HEALTHY,) * config.geometry.n
        self.excluded: list[int] = []
        self.exclusion_log: list[tuple[int, tuple[str, ...], str]] = []
        self.probation: dict[int, int] = {}
        self.active: tuple[int, ...] = ()
        self.active_list: list[int] = []
        self.mode = ""

    def _design(self, active: tuple[int, ...]) -> Design:
        cfg = self._config
        bank = HypothesisBank(
            cfg.geometry.H,
            active,
            max_faults=cfg.isolation.max_simultaneous_faults,
            false_alarm_probability=cfg.detection.false_alarm_probability * self._alpha_split,
            isolation_probability=cfg.isolation.isolation_probability * self._alpha_split,
            parity_design=cfg.parity.parity_design,
            misalignment_stddev=cfg.model.misalignment_stddev,
            scale_factor_stddev=cfg.model.scale_factor_stddev,
            groups=cfg.group_index,
            parity_dimensions=cfg.parity.parity_dimensions,
            threshold_scale=cfg.detection.threshold_scale,
            widening=cfg.widening,
            design_rate_stddev=cfg.parity.design_rate_stddev,
            bias_stddev=cfg.model.bias_stddev,
        )
        solver = LeastSquaresRate(cfg.geometry.H[list(active)], cfg.model.noise_stddev)
        dof = int(bank.dof[0]) if bank.dof.size else 0
        p = cfg.filtering.suspicion_probability
        rows = bank.design_rows
        return Design(bank, solver, float(special.chdtri(dof, p)) if dof else np.inf,
                      float(special.chdtri(rows, p)) if rows > dof else None)

    def set_active(self, active: tuple[int, ...], axes: np.ndarray | None) -> None:
        """Test and reconfigure with `active` from now on; `axes` the compensation
        filter's effective axes of every sensor (None without it)."""
        self.active = active
        self.active_list = list(active)
        if active not in self._designs:
            self._designs[active] = self._design(active)
        self.design = self._designs[active]
        self.bank = bank = self.design.bank
        #: the detection hypothesis' degrees of freedom (its rows of the stacked parity)
        self.dof0 = int(bank.dof[0]) if bank.dof.size else 0
        self.mode = redundancy_mode(len(active), self.group_sizes(active), self.bank.isolable)
        if axes is not None:
            self.bank.set_effective_axes(axes[list(active)])

    def set_threshold_scale(self, scale: float) -> None:
        for design in self._designs.values():
            design.bank.set_threshold_scale(scale)

    def group_sizes(self, active: tuple[int, ...]) -> list[int] | None:
        """How many active sensors each group still has (None: no groups)."""
        groups = self._config.group_index
        if groups is None:
            return None
        sizes: dict[int, int] = {}
        for a in active:
            sizes[groups[a]] = sizes.get(groups[a], 0) + 1
        return list(sizes.values())

    def indices(self, sensor_ids: Sequence[str]) -> set[int]:
        """The sensors of these ids; KeyError for an unknown id."""
        ids = self._config.sensor_ids
        unknown = [s for s in sensor_ids if s not in ids]
        if unknown:
            raise KeyError(f"unknown sensor id(s): {', '.join(map(str, unknown))} (the ids are "
                           f"{', '.join(ids)})")
        return {ids.index(s) for s in sensor_ids}

    def with_failed_groups(self, sensors: tuple[int, ...]) -> tuple[int, ...]:
        """`sensors` and the rest of every group among them that already lost a sensor: a
        second axis of an IMU failing is the IMU failing (its axes' errors grow apart, as
        when it sticks under motion, so they are isolated one at a time)."""
        groups = self._config.group_index
        if groups is None or not self.excluded:
            return sensors
        failed = {groups[i] for i in self.excluded}
        out = set(sensors) | {a for a in self.active if groups[a] in failed
                              and any(groups[i] == groups[a] for i in sensors)}
        return tuple(sorted(out))

    def exclude(self, sensors: tuple[int, ...], reason: str, sample: int,
                axes: np.ndarray | None) -> None:
        """Exclude `sensors` (logged with `reason` at `sample`); the design of the rest."""
        self.states = tuple(EXCLUDED if i in sensors else s for i, s in enumerate(self.states))
        self.excluded = sorted(set(self.excluded) | set(sensors))
        ids = self._config.sensor_ids
        self.exclusion_log.append((sample, tuple(ids[i] for i in sensors), reason))
        self.set_active(tuple(i for i in self.active if i not in sensors), axes)

    def readmit(self, sensors: Sequence[int], sample: int, axes: np.ndarray | None,
                probation: bool) -> tuple[str, ...]:
        """Take excluded `sensors` back, healthy (on probation while the filter learns
        their biases again: a gyro readmitted while still faulty must not have its fault
        learnt as a bias); their ids."""
        self.excluded = [i for i in self.excluded if i not in sensors]
        self.states = tuple(HEALTHY if i in sensors else s for i, s in enumerate(self.states))
        if probation:
            for i in sensors:
                self.probation[i] = sample + PROBATION_WINDOWS * self._config.detection.window
        ids = tuple(self._config.sensor_ids[i] for i in sensors)
        self.exclusion_log.append((sample, ids, "readmitted by hand"))
        self.set_active(tuple(sorted(set(self.active) | set(sensors))), axes)
        return ids

    def refresh_states(self, suspects: frozenset[int] | set[int]) -> None:
        """Every sensor not excluded: suspect if among `suspects`, else healthy."""
        self.states = tuple(s if s == EXCLUDED else SUSPECT if i in suspects else HEALTHY
                            for i, s in enumerate(self.states))
