"""The FDI engine's settings: :class:`FdiConfig`, validated from a parameter mapping
(the shared parameters of the interface and the FDI's own, `config.py`'s tables), with the
checks that need the geometry (sensor groups, parity dimensions, the design rates)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .config import FDI_PARAMETERS, SHARED_PARAMETERS, ConfigError, resolve
from .geometry import VISIBILITY_TOLERANCE, Geometry, GeometryError
from .isolability import isolability, twin_warning
from .parity import error_covariance, optimal_robust
from .sensitivity import check_array_size, sensitivity_cost

#: every default once, from the parameter tables of core/config.py
_DEFAULTS = {s.name: s.default for s in SHARED_PARAMETERS + FDI_PARAMETERS}


@dataclass(frozen=True)
class SensorModel:
    """The sensor model's noise and error priors (eq. (16)): white noise, misalignment,
    scale factor and bias (rad, -, rad/s, 1σ) and the bias' random walk."""

    noise_stddev: float
    misalignment_stddev: float = _DEFAULTS["misalignment_stddev"]
    scale_factor_stddev: float = _DEFAULTS["scale_factor_stddev"]
    bias_stddev: float = _DEFAULTS["bias_stddev"]
    bias_random_walk: float = _DEFAULTS["bias_random_walk"]

    @property
    def has_priors(self) -> bool:
        """Any misalignment, scale-factor or bias prior (the errors compensation learns)."""
        return any(v > 0 for v in (self.misalignment_stddev, self.scale_factor_stddev,
                                   self.bias_stddev))


@dataclass(frozen=True)
class DetectionSettings:
    """The test of each epoch: the detector (mvt, glt, glr), the window of eq. (10), the
    snapshot test beside it, the false-alarm probability and its threshold scale, and the
    GLR's longest change lag and mean run length between false alarms."""

    detector: str = _DEFAULTS["detector"]
    window: int = _DEFAULTS["window"]
    snapshot_test: bool = _DEFAULTS["snapshot_test"]
    false_alarm_probability: float = _DEFAULTS["false_alarm_probability"]
    threshold_scale: float = _DEFAULTS["threshold_scale"]
    glr_window: int = _DEFAULTS["glr_window"]
    glr_arl0: float = _DEFAULTS["glr_arl0"]


@dataclass(frozen=True)
class ParitySettings:
    """The parity design (eqs. (6)-(8)): the design, the directions it keeps, the rates it
    is robust at, and how the compensation error widens the tests."""

    parity_design: str = _DEFAULTS["parity_design"]
    parity_dimensions: int = _DEFAULTS["parity_dimensions"]
    parity_widening: str = _DEFAULTS["parity_widening"]
    design_rate_stddev: tuple[float, ...] = ()


@dataclass(frozen=True)
class IsolationSettings:
    """How isolation decides (consistent_sets, paper), its probability and error budget, the
    faults at once, the episode's timing, the intermittent rule and the rate during a
    detection."""

    isolation_probability: float = _DEFAULTS["isolation_probability"]
    isolation_rule: str = _DEFAULTS["isolation_rule"]
    isolation_error: float = _DEFAULTS["isolation_error"]
    max_simultaneous_faults: int = _DEFAULTS["max_simultaneous_faults"]
    confirm_epochs: int = _DEFAULTS["confirm_epochs"]
    ambiguity_epochs: int = _DEFAULTS["ambiguity_epochs"]
    clear_epochs: int = _DEFAULTS["clear_epochs"]
    glitch_samples: int = _DEFAULTS["glitch_samples"]
    intermittent_hits: int = _DEFAULTS["intermittent_hits"]
    intermittent_period: float = _DEFAULTS["intermittent_period"]
    withhold_rate_on_detection: bool = _DEFAULTS["withhold_rate_on_detection"]


@dataclass(frozen=True)
class FilterSettings:
    """The compensation filter (section 4): on, off or auto, its update period, the rate's
    process noise and the probability below which an epoch counts as suspicious."""

    compensation: str = _DEFAULTS["compensation"]
    compensation_period: int = _DEFAULTS["compensation_period"]
    rate_process_noise: float = _DEFAULTS["rate_process_noise"]
    suspicion_probability: float = _DEFAULTS["suspicion_probability"]


@dataclass(frozen=True)
class InputSettings:
    """The input: its topic and frame, the IMU each gyro belongs to, and the input gate's
    limits (a sensor's silence, a gap in the stream, the largest believable rate)."""

    rates_topic: str = _DEFAULTS["rates_topic"]
    input_frame_id: str = _DEFAULTS["input_frame_id"]
    #: the group of each sensor (configuration order); () = each sensor its own
    sensor_groups: tuple[str, ...] = ()
    missing_timeout: float = _DEFAULTS["missing_timeout"]
    max_gap: float = _DEFAULTS["max_gap"]
    max_rate: float = _DEFAULTS["max_rate"]


#: FdiConfig's groups of parameters, by attribute
GROUPS: dict[str, type] = {"model": SensorModel, "detection": DetectionSettings,
                           "parity": ParitySettings, "isolation": IsolationSettings,
                           "filtering": FilterSettings, "inputs": InputSettings}
#: the group of each parameter that is a field of one
GROUP_OF: dict[str, str] = {f.name: group for group, cls in GROUPS.items()
                            for f in fields(cls)}


@dataclass(frozen=True)
class FdiConfig:
    """Validated engine settings: the shared parameters of the interface and the FDI's own,
    in groups, each the settings of one part of the method.

    Attributes
    ----------
    geometry : Geometry
        The sensor ids and axes (`sensor_ids`, `sensor_axes`), checked.
    model : SensorModel
        The noise and error priors of eq. (16).
    detection : DetectionSettings
        The detector, its window and its false-alarm probability.
    parity : ParitySettings
        The parity design and its widening.
    isolation : IsolationSettings
        The isolation rule, the episode's timing, the rate during a detection.
    filtering : FilterSettings
        The compensation filter and its schedule.
    inputs : InputSettings
        The input topic, frame, sensor groups and the input gate's limits.
    frame_id : str
        The output frame.
    warnings : tuple of str
        What the configuration costs, said at start-up.

    Each group's fields are parameters of `config.py`'s tables, by their names, documented
    in docs/parameters.md; :meth:`replaced` changes some by those names.
    """

    geometry: Geometry
    model: SensorModel
    detection: DetectionSettings = DetectionSettings()
    parity: ParitySettings = ParitySettings()
    isolation: IsolationSettings = IsolationSettings()
    filtering: FilterSettings = FilterSettings()
    inputs: InputSettings = InputSettings()
    frame_id: str = _DEFAULTS["frame_id"]
    warnings: tuple[str, ...] = field(default=(), compare=False)

    def replaced(self, **changes: Any) -> FdiConfig:
        """A copy with some parameters changed, by their names (unchecked: the caller's
        values are taken as they are)."""
        by_group: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        for name, value in changes.items():
            if name in GROUP_OF:
                by_group.setdefault(GROUP_OF[name], {})[name] = value
            elif name in ("geometry", "frame_id"):
                top[name] = value
            else:
                raise TypeError(f"FdiConfig has no parameter {name!r}")
        for group, values in by_group.items():
            top[group] = replace(getattr(self, group), **values)
        return replace(self, **top)

    @classmethod
    def from_parameters(
        cls, params: Mapping[str, Any], *, ignore: Sequence[str] = ()
    ) -> FdiConfig:
        """From a flat parameter mapping (a parameter file's ``ros__parameters``)."""
        values, warnings = resolve(SHARED_PARAMETERS + FDI_PARAMETERS, params, ignore=ignore)
        if 0.0 < values["glr_arl0"] <= 1.0:
            raise ConfigError(f"glr_arl0 is {values['glr_arl0']}: a mean run length between "
                              "false alarms of more than 1 epoch, or 0 (1 / "
                              "false_alarm_probability)")
        try:
            geometry = Geometry.from_parameters(values.pop("sensor_ids"), values.pop("sensor_axes"))
        except GeometryError as exc:
            raise ConfigError(f"bad geometry: {exc}") from None
        check_array_size(geometry.n, values["max_simultaneous_faults"])
        values["sensor_groups"] = _groups(values["sensor_groups"], geometry)
        values["design_rate_stddev"] = _parity_settings(values, geometry)
        groups = {group: cls_(**{f.name: values[f.name] for f in fields(cls_)})
                  for group, cls_ in GROUPS.items()}
        return cls(geometry=geometry, frame_id=values["frame_id"], **groups,
                   warnings=(*warnings, *geometry.warnings, *_dimension_costs(values, geometry),
                             *twin_warning(geometry), *sensitivity_cost(values, geometry)))

    @property
    def group_index(self) -> tuple[int, ...] | None:
        """Each sensor's group as a number (the order groups first appear); None when every
        sensor is its own group."""
        groups = self.inputs.sensor_groups
        if not groups or len(set(groups)) == len(groups):
            return None
        first: dict[str, int] = {}
        return tuple(first.setdefault(g, len(first)) for g in groups)

    @property
    def sensor_ids(self) -> tuple[str, ...]:
        return self.geometry.sensor_ids

    @property
    def widening(self) -> str:
        """parity_widening resolved: 'auto' is per_direction where the calibrated claim (c)
        shows it helps, compensation off with error priors (and not glr, which has no
        per-direction widening), max_eigenvalue elsewhere."""
        if self.parity.parity_widening != "auto":
            return self.parity.parity_widening
        return "per_direction" if self.filtering.compensation == "off" and \
            self.model.has_priors and self.detection.detector != "glr" else "max_eigenvalue"

    @property
    def compensation_enabled(self) -> bool:
        if self.filtering.compensation == "auto":
            return self.model.has_priors or self.model.bias_random_walk > 0
        return self.filtering.compensation == "on"


def _groups(groups: Sequence[str], geometry: Geometry) -> tuple[str, ...]:
    """`sensor_groups` checked against the geometry: one non-empty name per sensor."""
    if not groups:
        return ()
    n = len(geometry.sensor_ids)
    if len(groups) != n:
        raise ConfigError(f"sensor_groups has {len(groups)} names for {n} sensors (one group "
                          "name per sensor of sensor_ids, in its order)")
    empty = [geometry.sensor_ids[i] for i, g in enumerate(groups) if not g.strip()]
    if empty:
        raise ConfigError(f"sensor_groups: an empty group name for {empty[0]}")
    return tuple(groups)


def _parity_settings(values: Mapping[str, Any], geometry: Geometry) -> tuple[float, ...]:
    """parity_dimensions, parity_widening and design_rate_stddev checked against the
    design, the detector and the geometry; design_rate_stddev as a tuple."""
    rates = tuple(values["design_rate_stddev"])
    if rates and (len(rates) != 3 or min(rates) < 0.0):
        raise ConfigError(f"design_rate_stddev is {list(rates)}: 3 RMS rates (x, y, z) of 0 "
                          "or more, rad/s, or empty")
    dims = values["parity_dimensions"]
    if dims and values["parity_design"] != "optimal_robust":
        raise ConfigError("parity_dimensions keeps the most robust directions of the "
                          "optimal_robust design: set parity_design optimal_robust, or 0")
    full = len(geometry.sensor_ids) - 3
    if dims > full:
        raise ConfigError(f"parity_dimensions is {dims}, but {len(geometry.sensor_ids)} "
                          f"sensors have {full} parity directions")
    if values["parity_widening"] == "per_direction" and values["detector"] == "glr":
        raise ConfigError("parity_widening per_direction is not implemented for detector glr "
                          "(its sums are widened by one λ): use mvt or glt, or max_eigenvalue")
    return rates


#: parity_dimensions m: the m kept directions' error variances must stay below the dropped
#: ones' by more than this share of the largest (else the choice is arbitrary)
ROBUST_GAP = 1e-6


def _design_covariance(values: Mapping[str, Any], geometry: Geometry) -> np.ndarray:
    """Q of eq. (16) at the design's rates (design_rate_stddev; default 1 rad/s each)."""
    rates = values["design_rate_stddev"]
    return error_covariance(geometry.H, values["misalignment_stddev"],
                            values["scale_factor_stddev"],
                            np.diag(np.square(rates)) if rates else None)


def _dimension_costs(values: Mapping[str, Any], geometry: Geometry) -> tuple[str, ...]:
    """What parity_dimensions costs this geometry in isolability, said at start-up; a
    ConfigError where the m directions it keeps are no more robust than the ones it drops
    (the directions' error variances equal at the cut: no misalignment or scale-factor
    prior, or an array as symmetric as the cone): which m would be kept is then rounding;
    and where they do not see a sensor the array sees (its fault would go undetected)."""
    dims = values["parity_dimensions"]
    if not 0 < dims < geometry.n - 3:
        return ()
    Q = _design_covariance(values, geometry)
    V = optimal_robust(geometry.H, uncertainty=Q)
    lam = np.einsum("ij,jk,ik->i", V, Q, V)  # V Q Vᵀ is diagonal: eqs. (6)-(7)'s eigenvalues
    if not lam[-1] > 0.0 or lam[dims] - lam[dims - 1] <= ROBUST_GAP * lam[-1]:
        shown = ", ".join(f"{x:.3g}" for x in lam)
        raise ConfigError(
            f"parity_dimensions {dims}: the {dims} most robust parity directions are no more "
            f"robust than the others (their error variances per rad²/s² at the design rates: "
            f"{shown}), so which are kept would be arbitrary. Directions differ only with a "
            "misalignment or scale-factor prior and a design_rate_stddev that differs by "
            "axis (the same rate on every axis makes every direction as robust as any "
            "other), on an array without the cone's symmetry (README, 'Where directions "
            "can differ at all'): set those, or parity_dimensions 0 (all directions)")
    seen = np.sum(V[:dims] ** 2, axis=0)  # the share of each sensor's fault kept
    lost = [sid for sid, kept, whole in zip(geometry.sensor_ids, seen,
                                            geometry.fault_visibility, strict=True)
            if kept < VISIBILITY_TOLERANCE <= whole]
    if lost:
        raise ConfigError(
            f"parity_dimensions {dims}: the directions kept do not see {', '.join(lost)} "
            f"(fault visibility below {VISIBILITY_TOLERANCE:g} within them): a fault there "
            "would go undetected, and its reading into the rate; keep more directions, or "
            "0 (all)")
    notes = isolability(geometry, dims, Q).notes
    return tuple(n for n in notes if n.startswith(("parity_dimensions", "single faults",
                                                   "faults invisible", "double faults")))
