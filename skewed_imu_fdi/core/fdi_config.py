"""The FDI engine's settings: :class:`FdiConfig`, validated from a parameter mapping
(the shared parameters of the interface and the FDI's own, `config.py`'s tables), with the
checks that need the geometry (sensor groups, parity dimensions, the design rates)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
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
class FdiConfig:
    """Validated engine settings: the shared parameters of the interface and the FDI's own.

    Attributes
    ----------
    geometry : Geometry
        The sensor ids and axes (`sensor_ids`, `sensor_axes`), checked.
    noise_stddev, misalignment_stddev, scale_factor_stddev, bias_stddev, bias_random_walk
        The sensor model's noise and error priors (eq. (16)).
    detector, parity_design, parity_dimensions, parity_widening, threshold_scale
        The test (mvt, glt, glr), the parity design and how the compensation error widens
        the tests.
    window, snapshot_test, false_alarm_probability, isolation_probability
        The window of eq. (10), the test of each epoch, the tests' probabilities.
    glr_window, glr_arl0
        The GLR's longest change lag and its mean run length between false alarms.
    isolation_rule, isolation_error, max_simultaneous_faults
        How isolation decides (consistent_sets, paper), its error budget, the faults at once.
    confirm_epochs, ambiguity_epochs, clear_epochs, glitch_samples
        The episode's timing.
    intermittent_hits, intermittent_period
        How many one-epoch alarms on one sensor, within what time, isolate it.
    compensation, compensation_period, rate_process_noise, suspicion_probability
        The compensation filter (section 4) and its schedule.
    design_rate_stddev
        The rates the parity design is robust at.
    withhold_rate_on_detection, max_rate, max_gap, missing_timeout
        The rate during a detection, and the input gate's limits.
    frame_id, rates_topic, input_frame_id, sensor_groups
        The output frame, the input topic and frame, the IMU each gyro belongs to.
    warnings : tuple of str
        What the configuration costs, said at start-up.

    Every field is a parameter of `config.py`'s tables, documented in docs/parameters.md.
    """

    geometry: Geometry
    noise_stddev: float
    misalignment_stddev: float = _DEFAULTS["misalignment_stddev"]
    scale_factor_stddev: float = _DEFAULTS["scale_factor_stddev"]
    bias_stddev: float = _DEFAULTS["bias_stddev"]
    bias_random_walk: float = _DEFAULTS["bias_random_walk"]
    frame_id: str = _DEFAULTS["frame_id"]
    detector: str = _DEFAULTS["detector"]
    glr_window: int = _DEFAULTS["glr_window"]
    glr_arl0: float = _DEFAULTS["glr_arl0"]
    parity_design: str = _DEFAULTS["parity_design"]
    parity_dimensions: int = _DEFAULTS["parity_dimensions"]
    threshold_scale: float = _DEFAULTS["threshold_scale"]
    parity_widening: str = _DEFAULTS["parity_widening"]
    design_rate_stddev: tuple[float, ...] = ()
    window: int = _DEFAULTS["window"]
    false_alarm_probability: float = _DEFAULTS["false_alarm_probability"]
    isolation_probability: float = _DEFAULTS["isolation_probability"]
    isolation_rule: str = _DEFAULTS["isolation_rule"]
    isolation_error: float = _DEFAULTS["isolation_error"]
    max_simultaneous_faults: int = _DEFAULTS["max_simultaneous_faults"]
    confirm_epochs: int = _DEFAULTS["confirm_epochs"]
    ambiguity_epochs: int = _DEFAULTS["ambiguity_epochs"]
    clear_epochs: int = _DEFAULTS["clear_epochs"]
    withhold_rate_on_detection: bool = _DEFAULTS["withhold_rate_on_detection"]
    snapshot_test: bool = _DEFAULTS["snapshot_test"]
    rate_process_noise: float = _DEFAULTS["rate_process_noise"]
    compensation_period: int = _DEFAULTS["compensation_period"]
    suspicion_probability: float = _DEFAULTS["suspicion_probability"]
    glitch_samples: int = _DEFAULTS["glitch_samples"]
    missing_timeout: float = _DEFAULTS["missing_timeout"]
    max_gap: float = _DEFAULTS["max_gap"]
    intermittent_hits: int = _DEFAULTS["intermittent_hits"]
    intermittent_period: float = _DEFAULTS["intermittent_period"]
    compensation: str = _DEFAULTS["compensation"]
    max_rate: float = _DEFAULTS["max_rate"]
    rates_topic: str = _DEFAULTS["rates_topic"]
    input_frame_id: str = _DEFAULTS["input_frame_id"]
    #: the group of each sensor (configuration order); () = each sensor its own
    sensor_groups: tuple[str, ...] = ()
    warnings: tuple[str, ...] = field(default=(), compare=False)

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
        return cls(geometry=geometry, **values,
                   warnings=(*warnings, *geometry.warnings, *_dimension_costs(values, geometry),
                             *twin_warning(geometry), *sensitivity_cost(values, geometry)))

    @property
    def group_index(self) -> tuple[int, ...] | None:
        """Each sensor's group as a number (the order groups first appear); None when every
        sensor is its own group."""
        if not self.sensor_groups or len(set(self.sensor_groups)) == len(self.sensor_groups):
            return None
        first: dict[str, int] = {}
        return tuple(first.setdefault(g, len(first)) for g in self.sensor_groups)

    @property
    def sensor_ids(self) -> tuple[str, ...]:
        return self.geometry.sensor_ids

    @property
    def widening(self) -> str:
        """parity_widening resolved: 'auto' is per_direction where the calibrated claim (c)
        shows it helps, compensation off with error priors (and not glr, which has no
        per-direction widening), max_eigenvalue elsewhere."""
        if self.parity_widening != "auto":
            return self.parity_widening
        priors = any(v > 0 for v in (self.misalignment_stddev, self.scale_factor_stddev,
                                     self.bias_stddev))
        return "per_direction" if self.compensation == "off" and priors and \
            self.detector != "glr" else "max_eigenvalue"

    @property
    def compensation_enabled(self) -> bool:
        if self.compensation == "auto":
            return any(
                v > 0
                for v in (self.misalignment_stddev, self.scale_factor_stddev, self.bias_stddev,
                          self.bias_random_walk)
            )
        return self.compensation == "on"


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
