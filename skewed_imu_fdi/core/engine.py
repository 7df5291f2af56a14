"""The FDI engine: one epoch in, one result out. `fdi_node` and `replay` both call exactly
`FdiEngine.step`, so a bag replayed offline and streamed live give identical results.

Per epoch, a pipeline of stages, each in its own module:

1. the input gate (`input_gate`): stamps, shapes, non-physical and silent readings;
2. the compensation (section 4, `compensation`): residual readings and the rate, with the
   error its uncertainty adds (`compensation_error`) and its schedule (`calibration`);
3. the tests and the window (`window`, `decision`): every hypothesis' parity statistic of
   this epoch and of the window mean (eq. (10)), widened by the compensation error at the
   rates its residuals were taken at (this epoch's for the snapshot test, the window-mean
   rate for the window test);
4. the decision (`decision.decide_epoch`: GLT or MVT, eqs. (8)–(15)) and the episode
   (`episode`): detect, confirm, report ambiguity, clear;
5. the redundancy management (here): exclude and latch isolated sensors, recompute the
   parity design for the remaining set;
6. the rate from the healthy sensors (`reconfiguration`).

The engine holds the stages' state and applies what they decide; `results` holds what it
answers (:class:`StepResult`, :class:`EngineStatus`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy import special

from .calibration import Calibration
from .compensation import CompensationFilter, Linearisation
from .compensation_error import CompensationError
from .config import FDI_PARAMETERS, SHARED_PARAMETERS, ConfigError, resolve
from .decision import (
    NO_DECISION,
    QUIET,
    Decision,
    HypothesisBank,
    decide_epoch,
    decide_glr_epoch,
    hypothesis_name,
)
from .episode import NOTHING, EpisodeAction, EpisodeManager
from .geometry import VISIBILITY_TOLERANCE, Geometry, GeometryError
from .glr import GlrStage
from .input_gate import ACCEPTED, GAP, PARTIAL, InputGate
from .isolability import isolability, pair_separation, separation_text, twin_warning
from .isolation import FaultEvidence, IsolationTest, Verdict
from .noise import NoiseMonitor
from .parity import error_covariance, optimal_robust, potter
from .partial import ReportingSets
from .reconfiguration import LeastSquaresRate, redundancy_mode
from .results import (
    AMBIGUOUS,
    DETECTED,
    EXCLUDED,
    HEALTHY,
    ISOLATED,
    SUSPECT,
    BlockResult,
    EngineStatus,
    Event,
    IsolationLook,
    QuietRun,
    StepResult,
)
from .sensitivity import check_array_size, sensitivity_cost
from .window import GlitchGate, SlidingWindow

#: above this factor on the detectable fault the summary diagnostic WARNs "less sensitive"
WIDENED_MDF = 1.5
#: above this compensation_uncertainty (the detectable fault more than doubled) the filter
#: updates at every epoch again
RELEARN_UNCERTAINTY = 3.0
#: the most epochs `FdiEngine.step_block` processes at once, and the most parity values
#: (epochs × stacked rows) it holds at once: its work arrays stay in the cache
BULK_RUN = 2048
BULK_MIN = 64
BULK_VALUES = 65_536


#: how long a readmitted sensor's bias estimate is watched, windows (`FdiEngine.readmit`)
PROBATION_WINDOWS = 20
#: a readmitted sensor whose bias is estimated beyond this many times its prior is faulty
PROBATION_BIAS = 5.0

#: every default once, from the parameter tables of core/config.py
_DEFAULTS = {s.name: s.default for s in SHARED_PARAMETERS + FDI_PARAMETERS}


@dataclass(frozen=True)
class FdiConfig:
    """Validated engine settings (CONTRACT.md shared parameters + the FDI's own)."""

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


class _Compensation:
    """What the compensation stage gives the tests and the rate for one epoch."""

    __slots__ = ("filter", "residuals", "rate", "linearisation", "uncertainty")

    def __init__(self, flt: CompensationFilter | None, residuals: np.ndarray,
                 rate: np.ndarray | None, linearisation: Linearisation | None,
                 uncertainty: float) -> None:
        self.filter = flt  # None: no filter, or it rests (fewer than 3 sensors)
        self.residuals = residuals  # the readings less the estimated biases (n)
        self.rate = rate  # the body rate from the active sensors (3)
        self.linearisation = linearisation  # a new one at the filter's epochs, else None
        self.uncertainty = uncertainty  # the compensation error this epoch's test sees (σ²)


class _Tests:
    """The tests of one epoch."""

    __slots__ = ("decision", "window", "snapshot", "windowed")

    def __init__(self, decision: Decision, window: np.ndarray | None,
                 snapshot: np.ndarray | None, windowed: bool) -> None:
        self.decision = decision
        self.window = window  # the window statistic per hypothesis
        self.snapshot = snapshot  # this epoch's own statistic per hypothesis
        self.windowed = windowed  # whether the window test counted (not while calibrating)


class _Stretch:
    """A stretch of admitted epochs `FdiEngine.step_block` tries to process at once: its
    stamps S and readings Mb, stacked parity values Z, rates W and their λ (unc), each
    epoch's own statistics T1; what the glitch gate held before it and releases to the
    window (Xz, Xw: the epochs in the order they join it, `released` of them after each
    epoch), the window's k, λ and statistics T per epoch; the λ caches before and the
    calls that changed them (for `CompensationError.restore_cache`); b epochs left. With
    the GLR, Xw and Xz are its cumulative sums, k its lags and glr its statistic per
    epoch."""

    __slots__ = ("S", "Mb", "Z", "held", "W", "unc", "T1", "b", "released", "Xz", "Xw", "k",
                 "zbar", "unc_w", "T", "cache0", "cache1", "glr")

    def __init__(self, S: np.ndarray, Mb: np.ndarray, Z: np.ndarray, held: list) -> None:
        self.S, self.Mb, self.Z, self.held = S, Mb, Z, held
        self.W: np.ndarray | None = None
        self.unc: np.ndarray | None = None
        self.Xw: np.ndarray | None = None
        self.cache1: tuple[Any, list] | None = None


class _PendingUpdate(NamedTuple):
    """A filter update left for :meth:`FdiEngine.complete`."""

    linearisation: Linearisation
    suspicious: bool  # the errors are not learnt from this epoch
    excluded: tuple[int, ...]  # the set as it was tested
    stamp_ns: int


class FdiEngine:
    """Fault detection, isolation and reconfiguration for one skewed gyro array."""

    def __init__(self, config: FdiConfig) -> None:
        self.config = config
        self.geometry = config.geometry
        self.sensor_ids = config.geometry.sensor_ids
        self._index = {s: i for i, s in enumerate(self.sensor_ids)}
        n = self.geometry.n
        self.n = n
        self.sigma = config.noise_stddev
        # two tests per hypothesis (window and this epoch): each gets half the probability
        self._snapshot = config.snapshot_test and config.window > 1
        self._alpha_split = 0.5 if self._snapshot else 1.0
        self.episode = EpisodeManager(
            confirm_epochs=config.confirm_epochs, glitch_samples=config.glitch_samples,
            ambiguity_epochs=config.ambiguity_epochs or config.window,
            clear_epochs=config.clear_epochs or config.window,
            intermittent_hits=config.intermittent_hits,
            intermittent_period=config.intermittent_period)
        self._banks: dict[tuple[int, ...], HypothesisBank] = {}
        self._rates: dict[tuple[int, ...], LeastSquaresRate] = {}
        self._states = [HEALTHY] * n
        self.excluded: list[int] = []
        self.exclusion_log: list[tuple[int, tuple[str, ...], str]] = []
        #: readmitted sensors whose bias estimate is watched: sensor -> until which sample
        self._probation: dict[int, int] = {}
        self.events: list[Event] = []
        self.sample = -1
        self.rejected: dict[str, int] = {}
        self.last_statistics: np.ndarray = np.zeros(0)
        self.last_snapshot_statistics: np.ndarray = np.zeros(0)
        self.last_dfi: np.ndarray = np.zeros(0)
        self.last_decision = NO_DECISION
        #: isolation_rule consistent_sets: the episode's isolation test and its last verdict
        self._sets = config.isolation_rule == "consistent_sets"
        # an episode counts its failures (IsolationTest.spend) on arrays of single gyros; an
        # IMU array's group, once one axis is out, loses the rest with it (its own rule)
        self._counts_failures = config.group_index is None
        self.isolation = IsolationTest(config.isolation_error)
        #: and whether the epochs since the detection that passed the glitch gate hold a fault
        self.evidence = FaultEvidence(config.isolation_error)
        self.verdict: Verdict | None = None
        #: per sensor outside the suspects, the variance (σ²) of a fault it may still carry
        self._hidden: dict[int, float] = {}
        #: the sensors the last rate during a detection came from (consistent_sets)
        self._rate_from: tuple[int, ...] = ()
        #: the isolation test's last look of the episode, and whether an episode was on
        #: at this epoch (its result then carries the look)
        self.last_look: IsolationLook | None = None
        self._in_episode = False
        self._init_compensation(config)
        self._init_input_gate(config)
        #: σ measured from the parity residual, against noise_stddev
        self.noise = NoiseMonitor(config.noise_stddev)
        self._set_active(tuple(range(n)))
        self._window = SlidingWindow(config.window, n, self.bank.n_rows)
        #: the bank last_statistics and last_dfi were computed on
        self._statistics_bank = self.bank
        self._glitch_gate = GlitchGate(config.glitch_samples if config.window > 1 else 0)
        #: the sequential detector (detector glr), its running max of λ, its last
        #: (statistic, threshold, change lag)
        self._glr = None if config.detector != "glr" else GlrStage(
            n, config.glr_window, config.glr_arl0 or 1.0 / config.false_alarm_probability)
        self._unc_epochs = config.glr_window if self._glr is not None else 1
        self._design_glr()
        self._states_tuple = tuple(self._states)
        self._bulk_next = BULK_RUN  # the length of step_block's next quiet run to try
        #: parity_widening resolved once (the tests ask it at every epoch)
        self._per_direction = config.widening == "per_direction"

    def _init_compensation(self, config: FdiConfig) -> None:
        """The compensation filter (section 4) and what the tests and rates cache of it."""
        self.filter: CompensationFilter | None = None
        if config.compensation_enabled:
            self.filter = CompensationFilter(
                self.geometry.H,
                noise_stddev=config.noise_stddev,
                misalignment_stddev=config.misalignment_stddev,
                scale_factor_stddev=config.scale_factor_stddev,
                bias_stddev=config.bias_stddev,
                bias_random_walk=config.bias_random_walk,
                rate_process_noise=config.rate_process_noise,
            )
        self.calibration = Calibration(self.filter is not None, config.window,
                                       config.noise_stddev)
        self.compensation_uncertainty = 0.0
        self._lin: Linearisation | None = None
        self._next_update = 0
        #: the error terms of the tests and the rate (slots of parity_uncertainty: this
        #: epoch's test, the window test, the calibration's fastest rate, the isolation test,
        #: the fault evidence)
        self.errors = None if self.filter is None else \
            CompensationError(self.filter, config.noise_stddev, slots=5)
        #: sqrt(1 + k·λ): how much the compensation error widens the window test's MDF
        self.window_widening = 1.0
        # the filter update of the last epoch, when its step was told to defer it
        self._pending: _PendingUpdate | None = None

    def _init_input_gate(self, config: FdiConfig) -> None:
        """The input gate, and the parity banks and counts of epochs with silent gyros."""
        self.gate = InputGate(self.sensor_ids, max_rate=config.max_rate, max_gap=config.max_gap,
                              missing_timeout=config.missing_timeout,
                              dropout_span=max(config.window, 20))
        self._suspicion: dict[tuple[int, ...], float] = {}
        #: parity_dimensions keeps fewer directions than the filter learns from: the χ²
        #: threshold of the filter's own parity innovation over the whole space (None: the
        #: bank tests the whole space already)
        self._whole_suspicion: dict[tuple[int, ...], float | None] = {}
        #: what the gyros that reported allow, for epochs with some of them silent
        self.partial = ReportingSets(
            self.geometry.H, config.noise_stddev,
            false_alarm_probability=config.false_alarm_probability * self._alpha_split,
            parity_design=config.parity_design,
            misalignment_stddev=config.misalignment_stddev,
            scale_factor_stddev=config.scale_factor_stddev)

    # ----------------------------------------------------------------- redundancy management
    def _group_sizes(self, active: tuple[int, ...]) -> list[int] | None:
        """How many active sensors each group still has (None: no groups)."""
        groups = self.config.group_index
        if groups is None:
            return None
        sizes: dict[int, int] = {}
        for a in active:
            sizes[groups[a]] = sizes.get(groups[a], 0) + 1
        return list(sizes.values())

    def _set_active(self, active: tuple[int, ...]) -> None:
        self.active = active
        self._active_list = list(active)
        if active not in self._banks:
            cfg = self.config
            self._banks[active] = HypothesisBank(
                self.geometry.H,
                active,
                max_faults=cfg.max_simultaneous_faults,
                false_alarm_probability=cfg.false_alarm_probability * self._alpha_split,
                isolation_probability=cfg.isolation_probability * self._alpha_split,
                parity_design=cfg.parity_design,
                misalignment_stddev=cfg.misalignment_stddev,
                scale_factor_stddev=cfg.scale_factor_stddev,
                groups=cfg.group_index,
                parity_dimensions=cfg.parity_dimensions,
                threshold_scale=cfg.threshold_scale,
                widening=cfg.widening,
                design_rate_stddev=cfg.design_rate_stddev,
                bias_stddev=cfg.bias_stddev,
            )
            self._rates[active] = LeastSquaresRate(self.geometry.H[list(active)], self.sigma)
        self.bank = self._banks[active]
        self._dof0 = int(self.bank.dof[0]) if self.bank.dof.size else 0  # detection rows
        self.rate_solver = self._rates[active]
        self.mode = redundancy_mode(len(active), self._group_sizes(active), self.bank.isolable)
        if active not in self._suspicion:
            dof = int(self.bank.dof[0]) if self.bank.dof.size else 0
            self._suspicion[active] = (
                float(special.chdtri(dof, self.config.suspicion_probability)) if dof else np.inf
            )
            rows = self.bank.design_rows
            self._whole_suspicion[active] = (
                float(special.chdtri(rows, self.config.suspicion_probability))
                if rows > dof else None)
        if self.filter is not None:
            self.bank.set_effective_axes(self.filter.effective_axes()[list(active)])

    def set_threshold_scale(self, scale: float) -> None:
        """threshold_scale from now on, on every bank (a threshold calibrated by Monte
        Carlo; evaluate's calibrated claim (c) runs the start-up without decisions, then
        tests at it)."""
        if not scale > 0.0:
            raise ConfigError(f"threshold_scale is {scale!r}, must be > 0")
        self.config = dataclasses.replace(self.config, threshold_scale=float(scale))
        for bank in self._banks.values():
            bank.set_threshold_scale(float(scale))

    @property
    def detected(self) -> bool:
        """A detection is on (its episode has not ended in an isolation or a clear)."""
        return self.episode.detected

    # ------------------------------------------------------------------ maintenance
    def _indices(self, sensor_ids: Sequence[str]) -> set[int]:
        unknown = [s for s in sensor_ids if s not in self.sensor_ids]
        if unknown:
            raise KeyError(f"unknown sensor id(s): {', '.join(map(str, unknown))} (the ids are "
                           f"{', '.join(self.sensor_ids)})")
        return {self.sensor_ids.index(s) for s in sensor_ids}

    def exclude_by_hand(self, sensor_ids: Sequence[str]) -> list[str]:
        """Exclude these sensors now (maintenance), as an isolation would; the ids that
        were active and are now excluded. An open detection ends, as after an isolation:
        the sensors left are judged afresh (a fault among them is detected again). KeyError
        for an unknown id."""
        idx = tuple(sorted(self._indices(sensor_ids) & set(self.active)))
        if not idx:
            return []
        self.complete()
        self._exclude(idx, "excluded by hand")
        self._lin = None  # relinearise without them (the filter's set changed)
        if self.episode.detected:  # judged afresh without them (a fault left is detected again)
            self.episode.reset()
        self._refresh_states()
        return [self.sensor_ids[i] for i in idx]

    def resume_input(self) -> None:
        """The input paused on purpose (a lifecycle node deactivated, then activated): its
        first epoch after the pause starts the windows afresh as after a gap, however far
        ahead its stamp, instead of being held out as an outlying jump."""
        self.gate.resume()

    def readmit(self, sensor_ids: Sequence[str]) -> list[str]:
        """Take excluded sensors back (a repaired or replaced gyro): active and healthy
        again, the compensation filter's states of each restarted at their priors, the
        windows started afresh (they hold readings the readmitted sensors took while
        excluded). The ids readmitted. KeyError for an unknown id."""
        idx = sorted(self._indices(sensor_ids) & set(self.excluded))
        if not idx:
            return []
        self.complete()
        self.excluded = [i for i in self.excluded if i not in idx]
        for i in idx:
            self._states[i] = HEALTHY
            if self.filter is not None:
                self.filter.restart_sensor(i)
                # on probation while the filter learns its bias again: a gyro readmitted
                # while still faulty must not have its fault learnt as a bias
                self._probation[i] = self.sample + PROBATION_WINDOWS * self.config.window
        ids = tuple(self.sensor_ids[i] for i in idx)
        self.exclusion_log.append((self.sample, ids, "readmitted by hand"))
        self._set_active(tuple(sorted(set(self.active) | set(idx))))
        self._lin = None  # relinearise with the readmitted sensors
        offset = None if self.filter is None else self.filter.biases()
        self._window.clear()
        self._glitch_gate.clear()
        self._window.reproject(self.bank, offset)  # sized for the new bank
        self._glitch_gate.reproject(self.bank, offset)
        self._design_glr()
        if self._glr is not None:
            self._glr.clear()
        self.gate.forget_silence(idx)  # their silence before counts no more; the others'
        # still does
        self._refresh_states()
        return list(ids)

    def _watch_probation(self, stamp_ns: int, events: list[Event]) -> None:
        """Readmitted sensors on probation (`readmit`): one whose bias the filter now
        estimates at more than PROBATION_BIAS times its prior (bias_stddev, or the bias
        walk's over a second) is still faulty, and is isolated again. A bias within that is
        a replaced gyro's own, and compensated; without a bias prior the tests see it."""
        flt = self.filter
        sd = 0.0 if flt is None else flt.sd_b
        b = flt.biases() if sd > 0 else None
        for i, until in list(self._probation.items()):
            if i in self.excluded or b is None or self.sample >= until:
                del self._probation[i]
            elif abs(b[i]) > PROBATION_BIAS * sd:
                del self._probation[i]
                self._emit(events, stamp_ns, ISOLATED, (i,))
                self._exclude((i,), f"readmitted, still faulty: bias estimated at "
                              f"{abs(b[i]) / sd:.3g} times its prior")
                self._lin = None

    def _with_failed_groups(self, sensors: tuple[int, ...]) -> tuple[int, ...]:
        """`sensors` and the rest of every group among them that already lost a sensor: a
        second axis of an IMU failing is the IMU failing (its axes' errors grow apart, as
        when it sticks under motion, so they are isolated one at a time)."""
        groups = self.config.group_index
        if groups is None or not self.excluded:
            return sensors
        failed = {groups[i] for i in self.excluded}
        out = set(sensors) | {a for a in self.active if groups[a] in failed
                              and any(groups[i] == groups[a] for i in sensors)}
        return tuple(sorted(out))

    def _exclude(self, sensors: tuple[int, ...], reason: str) -> None:
        for i in sensors:
            self._states[i] = EXCLUDED
        self.excluded = sorted(set(self.excluded) | set(sensors))
        self.exclusion_log.append((self.sample, tuple(self.sensor_ids[i] for i in sensors), reason))
        self.noise.episode_isolated()
        self._set_active(tuple(i for i in self.active if i not in sensors))
        offset = None if self.filter is None else self.filter.biases()
        self._window.reproject(self.bank, offset)
        self._glitch_gate.reproject(self.bank, offset)
        self._design_glr()

    def _emit(self, events: list[Event], stamp_ns: int, kind: str, sensors: Sequence[int]) -> None:
        ev = Event(stamp_ns, self.sample, kind, tuple(self.sensor_ids[i] for i in sorted(sensors)))
        events.append(ev)
        self.events.append(ev)

    # ------------------------------------------------------------------------------- step
    def readings_array(self, readings: Mapping[str, float]) -> np.ndarray:
        """Readings by sensor id → array in configuration order (NaN where missing)."""
        m = np.full(self.n, np.nan)
        idx = self._index
        unknown = [k for k in readings if k not in idx]
        if unknown:
            raise KeyError(", ".join(sorted(map(str, unknown))))
        for k, v in readings.items():
            m[idx[k]] = v
        return m

    def step(self, stamp_ns: int, readings: Mapping[str, float]) -> StepResult:
        """Process one epoch of readings by sensor id (rad/s)."""
        try:
            m = self.readings_array(readings)
        except KeyError as exc:
            return self.reject(stamp_ns, f"unknown names: {exc.args[0]}", "unknown_names")
        except (TypeError, ValueError):
            return self.reject(stamp_ns, "readings are not numbers", "not_a_number")
        return self.step_array(stamp_ns, m)

    def step_array(self, stamp_ns: int, m: np.ndarray, *, defer: bool = False) -> StepResult:
        """Process one epoch; `m` in configuration order, NaN for a missing reading.

        The stages: the input gate, the compensation (section 4), the tests and the window
        (eqs. (8)–(15)) with the redundancy management, and the rate. The epoch's rate comes
        from the estimates before its own filter update (the update refines them for the next
        epochs). With `defer`, the update is left for :meth:`complete` (or the next call), so
        that a live caller can publish the rate first; the results are the same either way.
        """
        if self._pending is not None:
            self.complete()
        stamp_ns = int(stamp_ns)
        self._in_episode = False
        bank = self.bank  # the hypotheses this epoch is tested on
        held = self._input_gate(stamp_ns, m)  # a refused or a partial epoch's result
        if held is not None:
            return held if not held.accepted else self._with_statistics(held, bank)
        events: list[Event] = []
        if self._probation:
            self._watch_probation(stamp_ns, events)
        comp = self._compensate(stamp_ns, m)
        tests = self._test(stamp_ns, m, comp, events)
        rate, cov = self._rate(stamp_ns, m, comp, tests)
        result = StepResult(
            stamp_ns, self.sample, True, "", self._states_tuple, tuple(events), rate, cov,
            self.episode.detected, self.mode, self.calibration.calibrating, self.last_statistics,
            self.last_snapshot_statistics, self.last_dfi, bank,
            glr=None if self._glr is None else self._glr.state,
            isolation=self.last_look if self._in_episode else None,
        )
        if not defer and self._pending is not None:
            self.complete()
        return result

    def step_block(self, stamps: np.ndarray | Sequence[int], readings: np.ndarray,
                   *, statistics: bool = True,
                   until: Callable[[StepResult], bool] | None = None,
                   max_run: int = BULK_RUN) -> BlockResult:
        """Process a block of epochs (`readings` B × n in configuration order, NaN for a
        missing reading; `stamps` in ns) for offline use: what `step_array` epoch by epoch
        gives, with the quiet stretches between the compensation filter's updates computed
        at once (`_quiet_run`: projections, window sums and statistics of a stretch are a
        few matrix operations); every other epoch goes through `step_array` itself. The
        results equal epoch-by-epoch processing to rounding (README, 'Block
        processing'). Without `statistics`, the quiet runs carry no statistics per epoch
        (None: the caller does not want them; the engine's last ones are kept), which
        saves most of their cost for large arrays. With `until`, it stops after the first
        epoch that goes through `step_array` and whose result `until` holds for (the block
        result then covers fewer epochs than given), so that the caller can see the
        engine's state of that epoch (in a quiet run, the states, the decision and the
        excluded sensors do not change)."""
        stamps = np.asarray(stamps, dtype=np.int64).reshape(-1)
        M = np.asarray(readings, dtype=float)
        pieces: list[QuietRun | StepResult] = []
        B = stamps.shape[0]
        if M.shape != (B, self.n):
            raise ValueError(f"readings of shape {M.shape} for {B} stamps of {self.n} sensors")
        i = 0
        while i < B:
            run, stepped = self._quiet_run(stamps, M, i, min(B, i + max_run), statistics)
            if run is not None:
                pieces.append(run)
                i += len(run)
            if stepped and i < B:
                res = self.step_array(int(stamps[i]), M[i])
                pieces.append(res)
                i += 1
                if until is not None and until(res):
                    break
        return BlockResult(pieces)

    def step_quiet(self, stamps: np.ndarray, readings: np.ndarray, *,
                   statistics: bool = True) -> QuietRun | None:
        """The quiet run `step_block` would start these epochs with (None: the first one
        must go through `step_array`), processed; the engine is then in the state of the
        run's last epoch (`stamps` int64 and `readings` B × n as for `step_block`)."""
        return self._quiet_run(stamps, readings, 0, stamps.shape[0], statistics)[0]

    def _bulk_ready(self) -> int:
        """How many epochs from now on may be processed in bulk (0: the next one goes
        through `step_array`): quiet (no detection, MVT or GLT, no alarm held in the glitch
        gate),
        calibrated, the window started, the input stream settled, and until the filter's
        next update."""
        if self._pending is not None:
            self.complete()
        glr = self._glr
        held = self._window.count if glr is None else \
            glr.detector.count if glr.detector.directions.size else 0
        if self.episode.detected or not self.bank.n_rows or not held or \
                not self._glitch_gate.quiet or self._per_direction:
            return 0  # (per-direction widening: epoch by epoch only)
        gate = self.gate
        if gate.last_stamp_ns is None or gate.holding:
            return 0
        if glr is not None:  # its statistic holds every direction × grid lag per epoch
            cap = max(BULK_MIN, 4 * BULK_VALUES // glr.detector.directions.shape[1]
                      // glr.detector.lags.size)
        else:
            cap = max(BULK_MIN, min(BULK_RUN, BULK_VALUES // self.bank.n_rows))
        if self.filter is None:
            return cap
        if len(self.active) < 3 or self.relearning or self._lin is None or \
                self._lin.active != self.active or self.errors.active != self._lin.active:
            return 0
        return min(cap, max(0, self._next_update - self.sample - 1))

    def _quiet_run(self, stamps: np.ndarray, M: np.ndarray, start: int, stop: int,
                   full: bool) -> tuple[QuietRun | None, bool]:
        """The longest run of epochs from `start` (before `stop`) that `step_array` would
        pass as quiet, processed at once; and whether the epoch after it must go through
        `step_array` (it is not quiet, or the run could not start). With `full`, every
        hypothesis' statistics at every epoch; else the detection test's alone, and every
        hypothesis' at the run's last epoch (the engine's state).

        Three steps: this epoch's tests (`_quiet_snapshot`), the window's (`_quiet_window`),
        each cutting the run at its first alarm; then the state the run leaves
        (`_quiet_commit`)."""
        asked = min(stop - start, self._bulk_ready(), self._bulk_next)
        if asked <= 0:
            return None, True
        S, Mb = stamps[start : start + asked], M[start : start + asked]
        b = self._admitted(S, Mb)
        st = self._quiet_snapshot(S[:b], Mb[:b], full) if b else None
        if st is not None:
            b = self._quiet_window(st, full) if self._glr is None else self._quiet_glr(st, full)
        # a run cut short: the next one is tried at twice its length (not all of BULK_RUN,
        # most of which would be computed in vain if alarms come often)
        self._bulk_next = min(BULK_RUN, 2 * self._bulk_next) if b == asked else \
            max(BULK_MIN, 2 * b)
        if st is not None and self.filter is not None:  # the λ caches as the run left them
            self.errors.restore_cache(0, st.cache0[0], st.cache0[1], b)
            if st.cache1 is not None:
                self.errors.restore_cache(1, st.cache1[0], st.cache1[1], b)
        if not b or st is None:
            return None, True
        # cut short of `stop`, the next epoch is not quiet (or the filter updates at it)
        return self._quiet_commit(st, b, full), start + b < stop

    def _quiet_snapshot(self, S: np.ndarray, Mb: np.ndarray, full: bool) -> _Stretch | None:
        """Each epoch's own tests (as `_compensate` and `_test` do them) over a stretch of
        admitted epochs, cut before the first that alarms (the glitch gate would hold it);
        None if that is the first."""
        act, bank, flt, errors = self._active_list, self.bank, self.filter, self.errors
        R = Mb[:, act] if flt is None else Mb[:, act] - flt.biases()[act]
        st = _Stretch(S, Mb, R @ bank.effective.T, list(self._glitch_gate.queue))
        if flt is not None:
            st.W = R @ self._lin.A_pinv.T
            before = errors.cache(0)
            st.unc, calls = errors.parity_uncertainty_many(st.W, self._unc_epochs, 0)
            st.cache0 = (before, calls)
        unc = 0.0 if st.unc is None else st.unc
        st.T1 = bank.statistics_many(st.Z, 1, self.sigma, unc) if full else \
            bank.detection_statistics_many(st.Z[:, : self._dof0], 1, self.sigma, unc)
        alarm = (st.T1[:, 0] if full else st.T1) > bank.thresholds[0]
        b = int(np.argmax(alarm)) if alarm.any() else S.shape[0]
        if b and st.W is not None and any(h.rate is None for h in st.held):
            b = 0  # the gate holds an epoch of before the filter ran
        st.b = b
        if not b and st.W is not None:
            errors.restore_cache(0, st.cache0[0], st.cache0[1], 0)
        return st if b else None

    def _quiet_window(self, st: _Stretch, full: bool) -> int:
        """The window's tests after each epoch of the stretch (what the glitch gate releases
        to it, `SlidingWindow.sums_after`); how many epochs pass before the first that
        alarms."""
        b, held, gg = st.b, st.held, self._glitch_gate
        st.released = np.maximum(0, len(held) + np.arange(1, b + 1) - gg.g)
        n_rel = int(st.released[-1])
        new = slice(0, max(0, n_rel - len(held)))
        st.Xz = np.concatenate([
            np.array([h.parity for h in held[:n_rel]]).reshape(-1, st.Z.shape[1]), st.Z[new]])
        if st.W is not None:
            st.Xw = np.concatenate([np.array([h.rate for h in held[:n_rel]]).reshape(-1, 3),
                                    st.W[new]])
        Sz, Sw, counts = self._window.sums_after(st.Xz, st.Xw, None if full else self._dof0)
        k = st.k = counts[st.released]
        zbar = st.zbar = Sz[st.released] / k[:, None]
        st.unc_w = np.zeros(b)
        if st.W is not None:
            errors = self.errors
            before = errors.cache(1)
            unc_w, calls = errors.parity_uncertainty_many(Sw[st.released] / k[:, None], k, 1)
            st.cache1 = (before, calls)
            st.unc_w = unc_w + self.calibration.staleness**2 / k
        bank = self.bank
        st.T = bank.statistics_many(zbar, k, self.sigma, st.unc_w) if full else \
            bank.detection_statistics_many(zbar, k, self.sigma, st.unc_w)
        alarm = (st.T[:, 0] if full else st.T) > bank.thresholds[0]
        return int(np.argmax(alarm)) if alarm.any() else b

    def _quiet_glr(self, st: _Stretch, full: bool) -> int:
        """The GLR after each epoch of the stretch (`GlrDetector.statistics_after`, λ the
        running max of the compensation error); how many epochs pass before the first whose
        statistic exceeds the threshold (the GLR's quiet epoch: `decide_glr_epoch`)."""
        b, glr = st.b, self._glr
        det = glr.detector
        st.released = np.maximum(0, len(st.held) + np.arange(1, b + 1) - self._glitch_gate.g)
        samples = self.sample + 1 + np.arange(b)
        if st.W is not None:
            staleness = self.calibration.staleness**2 / self.config.window
            st.unc_w = glr.uncertainty_many(st.unc[:b] + staleness, samples)
        else:
            st.unc_w = np.zeros(b)
        stat, k, st.Xw, st.Xz = det.statistics_after(st.Z[:b], st.unc_w, self.sigma)
        st.glr, st.k = stat, k
        if full:
            st.T = self.bank.statistics_many(det.mean_after(st.Xz, k), k, self.sigma, st.unc_w)
        alarm = stat > det.threshold
        return int(np.argmax(alarm)) if alarm.any() else b

    def _quiet_commit(self, st: _Stretch, b: int, full: bool) -> QuietRun:
        """The state the first b epochs of the stretch leave, as `step_array` of each would:
        the input gate, the noise monitor, the glitch gate and the window, the last
        statistics; their result."""
        bank, held, window, sigma = self.bank, st.held, self._window, self.sigma
        self._admit_many(st.S[:b])
        first = self.sample + 1
        self.sample += b
        rows = st.Z[:b, : self._dof0]
        self.noise.push_many(rows if st.unc is None else
                             rows[st.unc[:b] <= self.noise.max_uncertainty], False)
        n_rel = int(st.released[b - 1])
        glr = None
        if self._glr is None:
            n_new = max(0, n_rel - len(held))
            Xr = np.concatenate([
                np.array([h.readings for h in held[:n_rel]]).reshape(-1, self.n),
                st.Mb[:n_new]])
            window.push_many(Xr, st.Xz[:n_rel],
                             None if st.Xw is None else st.Xw[:n_rel])
        else:  # the GLR's sums (its glitch gate releases epochs to no window)
            glr = self._quiet_glr_commit(st, b)
        W = None if st.W is None else st.W[:b]
        self._glitch_gate.push_quiet(st.Mb[:b], st.Z[:b], W, n_rel)
        if full:
            self.last_snapshot_statistics, self.last_statistics = st.T1[b - 1], st.T[b - 1]
        else:
            self.last_snapshot_statistics = bank.statistics(
                st.Z[b - 1], 1, sigma, 0.0 if st.unc is None else st.unc[b - 1])
            if self._glr is None:
                self.last_statistics = bank.statistics(window.mean(), window.count, sigma,
                                                       st.unc_w[b - 1])
            else:
                k = int(st.k[b - 1])
                self.last_statistics = bank.statistics(self._glr.detector.mean(k), k, sigma,
                                                       float(st.unc_w[b - 1]))
        dfi: np.ndarray | None = self.last_dfi
        if self.config.detector == "glt":  # its isolation functions, at every epoch
            dfi = self._quiet_dfi(st, b, full)
            self.last_dfi = dfi if dfi.ndim == 1 else dfi[-1]
            dfi = dfi if full else None
        self._statistics_bank = bank
        self.last_decision = NO_DECISION
        self.window_widening = math.sqrt(1.0 + st.k[b - 1] * st.unc_w[b - 1])
        if W is None:
            solver = self.rate_solver
            rates = st.Mb[:b, self._active_list] @ solver.gain.T if solver.available else None
            covs = solver.covariance if solver.available else None
        else:
            rates, covs = W, self.errors.rate_covariance_many(W)
        return QuietRun(first, st.S[:b], rates, covs, st.T[:b] if full else None,
                        st.T1[:b] if full else None, self._states_tuple, self.mode, bank, dfi,
                        glr)

    def _quiet_glr_commit(self, st: _Stretch, b: int
                          ) -> tuple[np.ndarray, float, np.ndarray]:
        """The GLR stage after the first b epochs of the stretch: its sums, λ's running max,
        its state; per epoch (G, h, k)."""
        glr = self._glr
        det = glr.detector
        det.push_many(st.Mb[:b], st.Xw, st.Xz)
        if st.W is not None:
            staleness = self.calibration.staleness**2 / self.config.window
            glr.uncertainty_many(st.unc[:b] + staleness, self.sample - b + 1 + np.arange(b),
                                 commit=True)
        glr.state = (float(st.glr[b - 1]), det.threshold, int(st.k[b - 1]))
        return st.glr[:b], det.threshold, st.k[:b]

    def _quiet_dfi(self, st: _Stretch, b: int, full: bool) -> np.ndarray:
        """GLT's DFI of the first b epochs of a quiet stretch as `decide_epoch` takes them:
        from each epoch's own parity values with the snapshot test, else from the window
        mean; per epoch (b × n_a) with `full`, else the last epoch's."""
        bank = self.bank
        if self._snapshot:
            z, k = st.Z[:b], np.ones(b)
        else:
            z, k = st.zbar[:b], st.k[:b]
        if full:
            return bank.glt_dfi_many(z, k, self.sigma)
        return bank.glt_dfi(z[b - 1], int(k[b - 1]), self.sigma)

    def _admitted(self, S: np.ndarray, Mb: np.ndarray) -> int:
        """How many of these epochs in a row the input gate passes as they are: stamps after
        the last by at most max_gap, every active reading finite and physical."""
        gate = self.gate
        prev = np.empty(S.shape[0], dtype=np.int64)
        prev[0] = gate.last_stamp_ns
        prev[1:] = S[:-1]
        dt = S - prev
        ok = (dt > 0) & (dt <= gate.max_gap_ns) & \
            (np.abs(Mb[:, self._active_list]) <= gate.max_rate).all(axis=1)
        return S.shape[0] if ok.all() else int(np.argmin(ok))

    def _admit_many(self, stamps: np.ndarray) -> None:
        """The input gate after the epochs `_admitted` passed (their `stamps`): what
        `InputGate.accept` of each leaves."""
        self.gate.accept_many(np.asarray(stamps, dtype=np.int64), self._active_list)

    def _with_statistics(self, result: StepResult, bank: HypothesisBank) -> StepResult:
        """A partial epoch's result with the statistics it was tested with."""
        return dataclasses.replace(
            result, statistics=self.last_statistics,
            snapshot_statistics=self.last_snapshot_statistics, dfi=self.last_dfi, bank=bank)

    def _input_gate(self, stamp_ns: int, m: np.ndarray) -> StepResult | None:
        """The input gate: the result of an epoch that is refused (a bad shape or stamp, an
        outlying jump ahead) or has readings missing or non-physical; None to go on with an
        epoch every active sensor reported (counted; after a long gap the window starts
        afresh)."""
        admitted = self.gate.admit(stamp_ns, m, self._active_list)
        if self.gate.take_restart() is not None:
            self._restart_time()
        if admitted == ACCEPTED:
            self.sample += 1
            return None
        if admitted == GAP:
            self.sample += 1
            # data from before a long gap says nothing about now: the window starts afresh
            self._window.clear()
            self._glitch_gate.clear()
            if self._glr is not None:
                self._glr.clear()
            return None
        if admitted == PARTIAL:
            return self._partial_epoch(stamp_ns, m)
        return self.reject(stamp_ns, *admitted)

    def _restart_time(self) -> None:
        """The clock went back and stayed (`InputGate`): what was measured on the old time
        base starts afresh as after a gap (the windows, the glitch gate, the GLR, the
        filter's time step, the intermittent counts); exclusions and estimates stay."""
        self._window.clear()
        self._glitch_gate.clear()
        if self._glr is not None:
            self._glr.clear()
        if self.filter is not None:
            self.filter.last_stamp_ns = None
        self.episode.intermittent.clear()

    @property
    def time_restarts(self) -> int:
        """How often the time base restarted (the clock went back, confirmed)."""
        return len(self.gate.restarts)

    @property
    def restart_text(self) -> str:
        """What the last restart of the time base was, for a WARN ('' before any)."""
        if not self.gate.restarts:
            return ""
        before, after = self.gate.restarts[-1]
        return (f"the clock went back {(before - after) / 1e9:.6g} s (stamp {before / 1e9:.6f} "
                f"s, then {after / 1e9:.6f} s, confirmed by the epochs that followed): a new "
                "time base; the test windows and the filter's time restart, exclusions stay "
                f"({len(self.gate.restarts)} restart(s) so far)")

    def _compensate(self, stamp_ns: int, m: np.ndarray) -> _Compensation:
        """The compensation stage (section 4): the residual readings, the body rate and the
        compensation error this epoch's test sees, with a new linearisation at the filter's
        epochs."""
        # below three sensors there is no rate to estimate: the filter rests
        flt = self.filter if len(self.active) >= 3 else None
        if flt is None:
            r = m if self.filter is None else m - self.filter.biases()
            return _Compensation(None, r, None, None, 0.0)
        # biases removed here; the bank's effective matrix removes the axis errors
        r = m - flt.biases()
        lin = None
        if self._lin is None or self.sample >= self._next_update or self.relearning:
            flt.predict(stamp_ns)
            lin = self._lin = flt.linearise(m, self.active)
        if self.errors.active != self._lin.active:
            self.errors.refresh(self._lin)  # the first epoch, or the first after an exclusion
        w = self._lin.A_pinv @ r[self._active_list]
        # the compensation error this epoch's test sees, at this epoch's rate; at the
        # filter's epochs as exact as a window's widening needs, for compensation_uncertainty
        # (k times it), which schedules the filter and the calibration and is reported
        if lin is not None:
            unc = self.errors.parity_uncertainty(w, self.config.window, 0)
            self.compensation_uncertainty = unc * self.config.window
        else:
            # the GLR's sums span up to glr_window epochs: its λ as exact as they need
            unc = self.errors.parity_uncertainty(w, self._unc_epochs, 0)
        if self.calibration.calibrating:
            self.calibration.track_peak(w, self.sample)
        return _Compensation(flt, r, w, lin, unc)

    def _test(self, stamp_ns: int, m: np.ndarray, comp: _Compensation,
              events: list[Event]) -> _Tests:
        """The tests: this epoch's and the window's statistics on every hypothesis, widened
        by the compensation error, the decision (GLT or MVT) and the redundancy management."""
        bank = self.bank
        calibrating = self.calibration.calibrating
        windowed = not calibrating
        decision = NO_DECISION
        T = T1 = None
        unc, w = comp.uncertainty, comp.rate
        unc_w = 0.0
        per_direction = self._per_direction
        if bank.n_rows:
            z = bank.project(comp.residuals[self._active_list])
            sigma = self.sigma
            if per_direction:  # each direction widened by its own error variance
                if w is None:  # no filter: the least-squares rate the priors act at
                    w = self.rate_solver.gain @ comp.residuals[self._active_list]
                unc = self._row_uncertainty(w)
            # the same tests on this epoch alone catch a large fault at its first sample
            T1 = bank.statistics(z, 1, sigma, unc)
            self.last_snapshot_statistics = T1
            self._statistics_bank = bank
            unc0 = float(np.max(unc[: self._dof0])) if per_direction else unc
            if not calibrating and unc0 <= self.noise.max_uncertainty:
                self.noise.push(z[: self._dof0], unc0, self.episode.detected)
            released = self._glitch_gate.push(m, z, w, bool(T1[0] > bank.thresholds[0]),
                                              self.sample)
            if self._sets and self.episode.detected and not self.isolation.spent:
                self._weigh_evidence(released, self._glitch_gate.released_samples)
            if self._glr is not None and not windowed:
                self._glr.idle()  # calibrating: the start-up's residuals say nothing
                k = 0
            elif self._glr is not None:
                # the design's staleness adds to the compensation error, as for the window
                staleness = self.calibration.staleness**2 / self.config.window
                k, zbar, T, unc_w = self._glr.test(
                    bank, m, z, sigma, None if w is None else unc + staleness, self.sample,
                    self._glitch_gate.dropped)
            else:
                for m0, z0, w0 in released:
                    self._window.push(m0, z0, w0)
                k = self._window.count
                if k:
                    zbar = self._window.mean()
                    if windowed and (per_direction or w is not None):
                        unc_w = self._mean_uncertainty(self._window.mean_rate(), k, 1)
                    T = bank.statistics(zbar, k, sigma, unc_w)
            if not k:  # nothing has cleared the glitch gate yet
                zbar, T = np.zeros_like(z), np.zeros_like(T1)
                windowed = False
            decision = self._decide(stamp_ns, z, zbar, k, T, T1, windowed, comp, w, events)
        else:
            self.last_statistics = np.zeros(0)
            k = 0
        self.last_decision = decision
        self.window_widening = math.sqrt(1.0 + k * float(np.max(unc_w[: self._dof0], initial=0.0))
                                         if isinstance(unc_w, np.ndarray) else 1.0 + k * unc_w)
        return _Tests(decision, T, T1, windowed)

    def _weigh_evidence(self, released: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]],
                        samples: list[int]) -> None:
        """consistent_sets, in an episode before its first exclusion: the epochs the glitch
        gate released since the detection, into the "no fault" test on their mean
        (`FaultEvidence`), widened as the isolation test's looks are."""
        ev, bank, since = self.evidence, self.bank, self.episode.detected_since
        if ev.bank is not bank:  # the parity of another bank: the evidence starts again
            ev.reset()
            ev.bank = bank
        for (_, z0, w0), s0 in zip(released, samples, strict=True):
            if s0 <= since or not ev.push(z0, w0):
                continue
            k, w_mean = ev.samples, ev.mean_rate()
            unc = 0.0 if w_mean is None or (self.errors is None and not self._per_direction) \
                else self._mean_uncertainty(w_mean, k, 4)
            T = bank.statistics(ev.mean(), k, self.sigma, unc)
            ev.look(float(T[0]), int(bank.dof[0]), bank.threshold_scale)

    def _mean_uncertainty(self, w: np.ndarray, k: int, slot: int) -> float | np.ndarray:
        """The compensation error's widening of a test on the mean of k epochs whose mean
        rate is w: the error at the mean rate (Φ is affine in ω), with the estimates all of
        its residuals now use, and the design's staleness; per stacked row for
        per-direction widening."""
        stale = self.calibration.staleness**2 / k
        if self._per_direction:
            return self._row_uncertainty(w) + stale
        return self.errors.parity_uncertainty(w, k, slot) + stale

    def _row_uncertainty(self, w: np.ndarray) -> np.ndarray:
        """parity_widening per_direction: each stacked row's error variance at the rate w
        (σ² units): the compensation filter's remaining uncertainty, or without it the
        error priors."""
        if self.errors is None:
            return self.bank.prior_row_uncertainty(w, self.sigma)
        return self.errors.row_uncertainty(self.bank.effective, w)

    def _design_glr(self) -> None:
        """The GLR stage on the current bank (its sums recomputed with the estimates)."""
        if self._glr is not None:
            self._glr.design(self.bank, None if self.filter is None else self.filter.biases())

    def _decide(self, stamp_ns: int, z: np.ndarray, zbar: np.ndarray, k: int, T: np.ndarray,
                T1: np.ndarray, windowed: bool, comp: _Compensation, w: np.ndarray | None,
                events: list[Event]) -> Decision:
        """The decision on this epoch's tests (`decide_epoch`), then the episode and
        redundancy management it calls for."""
        if self._glr is not None:
            state = self._glr.state
            ed = decide_glr_epoch(self.bank, alarm=state is not None and state[0] > state[1],
                                  lasting=state is not None and
                                  state[2] > self.config.glitch_samples,
                                  window=T, snapshot=T1, windowed=windowed,
                                  # the GLR's lag 1 is the test of one epoch: once it runs,
                                  # the whole false-alarm budget (glr_arl0) is its own
                                  snapshot_test=False, sets=self._sets)
        else:
            ed = decide_epoch(self.bank, self.config.detector, window=T, snapshot=T1,
                              z_mean=zbar, z=z, k=k, sigma=self.sigma, windowed=windowed,
                              snapshot_test=self._snapshot, sets=self._sets)
        if ed.dfi is not None:
            self.last_dfi = ed.dfi
        self.last_statistics = T
        if ed is QUIET and not self.episode.detected:
            return NO_DECISION  # no alarm, no episode: nothing to manage (the usual epoch)
        if ed.spike is not None and self._count_intermittent(ed.spike, stamp_ns, events):
            return NO_DECISION
        # while compensating, the first window has too little data to judge; after it
        # the tests are widened by the remaining estimate uncertainty
        if comp.filter is None or self.calibration.judging:
            if self._sets:
                self._isolate(ed.decision.detected, ed.window_alarm, stamp_ns, comp.residuals,
                              w, events)
            else:
                self._manage(ed.decision, stamp_ns, events, window_alarm=ed.window_alarm)
        return ed.decision

    def _isolate(self, detected: bool, window_alarm: bool, stamp_ns: int, r: np.ndarray,
                 w: np.ndarray | None, events: list[Event]) -> None:
        """isolation_rule consistent_sets: the episode's isolation test on the residuals r
        (and rate w) of every epoch after the detection, its verdict at the looks, and the
        episode logic and redundancy management it calls for (`EpisodeManager.
        update_sets`). The detection epoch itself is left out: the detection test chose it
        for its large parity, so its noise does not follow the hypotheses' χ² law."""
        ep = self.episode
        iso = self.isolation
        if not ep.detected:
            if not detected:
                return
            bank = self.bank  # before any look every explanation in scope holds
            iso.reset(int(bank.events[bank.scope].max(initial=0)))
            self.evidence.reset()
            self.evidence.bank = bank
            self.verdict = iso.verdict(bank.hypotheses, self._scope(bank), self.active)
            self._hidden, self.last_look = {}, None
        elif iso.push(r, w):  # (the first epoch after the detection is a look)
            self._look()
        self._in_episode = True
        if iso.spent and not self.verdict.minimal:
            # after an exclusion nothing the episode has left explains the data: a fault
            # beyond it, so a new episode on the reduced array, from this epoch
            ep.reset()
            bank = self.bank
            iso.reset(int(bank.events[bank.scope].max(initial=0)))
            self.verdict = iso.verdict(bank.hypotheses, self._scope(bank), self.active)
            self._hidden, self.last_look = {}, None
        elif not detected and (iso.detects(self.active) or
                               (not iso.spent and self.evidence.shown)):
            detected = window_alarm = True
        act = ep.update_sets(detected, self.verdict, self.sample, window_alarm,
                             goes_on=self._failures_left(self.verdict.exclude) > 0)
        if act.cleared or (act.isolated is not None and not ep.detected):
            self.verdict = None
        self._spend(act)
        self._act(act, stamp_ns, events)
        if act.isolated is not None and ep.detected:
            self._reduced_verdict()

    def _failures(self, sensors: Sequence[int]) -> int:
        """The failures (groups) a set of active sensors takes."""
        i = self.bank.index.get(tuple(sorted(sensors)))
        return len(sensors) if i is None else int(self.bank.events[i])

    def _failures_left(self, exclude: Sequence[int]) -> int:
        """The failures the episode could still explain after excluding `exclude`."""
        if not exclude or not self._counts_failures:
            return 0
        return self.isolation.failures - self._failures(exclude)

    def _spend(self, act: EpisodeAction) -> None:
        """An exclusion within the episode spends the failures it removed
        (`IsolationTest.spend`)."""
        if act.isolated is not None and self._counts_failures:
            self.isolation.spend(self._failures(act.isolated))

    def _reduced_verdict(self) -> None:
        """After an exclusion the episode goes on: the verdict of its rejections so far on
        the reduced bank, and the suspects it leaves."""
        bank = self.bank
        self.verdict = self.isolation.verdict(bank.hypotheses, self._scope(bank), self.active)
        self._hidden = {}  # (no rate until the next look bounds the sensors left)
        self.episode.suspects = self.verdict.suspects
        self._refresh_states()

    def _scope(self, bank: HypothesisBank) -> np.ndarray:
        """The hypotheses the episode weighs: the bank's scope, with the failures its
        exclusions spent taken off (`IsolationTest.scope`)."""
        return self.isolation.scope(bank.events, bank.scope)

    def _look(self) -> None:
        """A look of the isolation test: every hypothesis' statistic on the mean since the
        detection, widened by the compensation error at its mean rate; the rejections, the
        verdict, and the bias the sensors outside the suspects may still carry."""
        bank, iso = self.bank, self.isolation
        k = iso.samples
        w_mean = iso.mean_rate()
        unc = 0.0 if w_mean is None or (self.errors is None and not self._per_direction) \
            else self._mean_uncertainty(w_mean, k, 3)
        T = bank.statistics(bank.project(iso.mean()[self._active_list]), k, self.sigma, unc)
        iso.look(bank.hypotheses, bank.dof, T, self.active, bank.threshold_scale)
        scope = self._scope(bank)
        self.verdict = iso.verdict(bank.hypotheses, scope, self.active)
        self._hidden = iso.hidden_variance(self.verdict, bank.hypotheses, bank.dof,
                                           bank.column_shares(), self.active, unc,
                                           bank.threshold_scale)
        self.last_look = IsolationLook(T, iso.thresholds(bank.dof, bank.threshold_scale),
                                       iso.consistent(bank.hypotheses, scope,
                                                      self.active), k)

    def _epoch_explained(self, snapshot: np.ndarray | None) -> bool:
        """Whether this epoch's own tests (`snapshot`, on the bank they were computed on)
        accept every minimal explanation of the verdict: one epoch that contradicts them (a
        new fault, a spike, between two looks) gives no rate."""
        bank = self._statistics_bank
        if self.verdict is None or snapshot is None or snapshot.size != len(bank.hypotheses):
            return False
        index = bank.index
        for h in self.verdict.minimal:
            i = index.get(h)
            if i is None or snapshot[i] > bank.thresholds[i]:
                return False
        return True

    def _quarantined_rate(self, m: np.ndarray, flt: CompensationFilter | None,
                          snapshot: np.ndarray | None
                          ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """During a detection (consistent_sets): the rate through the active sensors no
        explanation blames, when they span 3-D and every explanation's test bounds the fault
        they may still carry (their covariance grows by it: `IsolationTest.
        hidden_variance`); else none."""
        clear = tuple(i for i in self.active if i not in self.episode.suspects)
        hidden = [self._hidden.get(i, math.inf) for i in clear]
        if len(clear) < 3 or not all(math.isfinite(h) for h in hidden) or \
                not self._epoch_explained(snapshot):
            return None, None
        rate, cov = self.partial.rate(clear, m, flt, None if flt is None else self.errors,
                                      np.array(hidden) * self.sigma**2)
        if rate is not None:
            self._rate_from = clear
        return rate, cov

    def _rate(self, stamp_ns: int, m: np.ndarray, comp: _Compensation,
              tests: _Tests) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The reconfigured rate and its covariance from the healthy sensors (during a
        detection, from those no explanation blames, or none as withhold_rate_on_detection
        says); at the filter's epochs, the update it leaves pending."""
        withhold = self.episode.detected and self.config.withhold_rate_on_detection
        quarantine = withhold and self._sets
        self._rate_from = ()
        flt = comp.filter
        if flt is None:
            if quarantine:
                return self._quarantined_rate(m, self.filter, tests.snapshot)
            if self.rate_solver.available and not withhold:
                return (self.rate_solver.gain @ comp.residuals[self._active_list],
                        self.rate_solver.covariance)
            return None, None
        rate = cov = None
        # a sensor excluded this epoch: no rate until the filter relinearises
        relinearise = self._lin.active != self.active
        if not relinearise and quarantine:
            rate, cov = self._quarantined_rate(m, flt, tests.snapshot)
        elif not relinearise and not withhold:
            rate, cov = comp.rate, self.errors.rate_covariance(comp.rate)
        if comp.linearisation is not None:
            T, T1 = tests.window, tests.snapshot
            suspicion = self._suspicion[self.bank.active]
            suspicious = (
                tests.decision.detected
                or self.episode.detected
                or (tests.windowed and T is not None and T[0] > suspicion)
                or (T1 is not None and T1[0] > suspicion)
                or self._whole_space_suspicious(comp.linearisation)
            )
            # the filter sees the set as it was tested (an exclusion applies next epoch)
            self._pending = _PendingUpdate(comp.linearisation, suspicious,
                                           tuple(self.excluded), stamp_ns)
        elif relinearise:
            self._lin = None
        return rate, cov

    def _whole_space_suspicious(self, lin: Linearisation) -> bool:
        """With parity_dimensions, the tests are blind to the directions left out, but the
        filter learns from all of them: a fault there (a sensor the kept directions barely
        see) would be learnt as its errors, and spread to the others'. So the filter's own
        parity innovation over the whole space, a χ² of n − 3 degrees of freedom, must not
        be suspicious either (its covariance holds the linearisation's second-order term:
        in a steady turn the statistic runs below its χ², so this guard is conservative
        there)."""
        threshold = self._whole_suspicion.get(self.bank.active)
        if threshold is None or not lin.W.shape[0]:
            return False
        nu = lin.W @ lin.innovation
        return float(nu @ np.linalg.solve(lin.Sp, nu)) > threshold

    def complete(self) -> None:
        """Run the filter update that a deferred step left (nothing if there is none): the
        EKF update, the parity design's recalibration and the end of calibration, then the
        error terms of the next epochs' tests and rates from the updated estimates."""
        pending = self._pending
        if pending is None:
            return
        self._pending = None
        lin, suspicious, excluded, stamp_ns = pending
        flt = self.filter
        assert flt is not None
        flt.update(lin, freeze_errors=suspicious, excluded=excluded)
        self._next_update = self.sample + self.config.compensation_period
        self._after_update(stamp_ns, lin.rate)
        if lin.active != self.active:
            self._lin = None  # a sensor was excluded: relinearise on the next epoch
        else:
            self.errors.refresh(self._lin)

    def _after_update(self, stamp_ns: int, rate: np.ndarray) -> None:
        """End the start-up phase and follow the estimates with the parity design when the
        calibration's schedule says so (`Calibration.after_update`)."""
        flt = self.filter
        act = self._active_list
        A, b = flt.effective_axes()[act], flt.biases()[act]
        cal = self.calibration
        ended, due = cal.after_update(stamp_ns, self.sample, self.compensation_uncertainty,
                                      self._peak_uncertainty, A, b, rate, self.bank)
        if ended:
            self._window.clear()  # residuals of unconverged estimates: start afresh
            self._glitch_gate.clear()
            if self._glr is not None:
                self._glr.clear()
        if due:
            self.bank.set_effective_axes(A)
            if not cal.calibrating:
                # the window's residuals with the estimates its widening describes (the
                # window mean's error is then Φ(ω̄)(θ − θ̂) for one θ̂)
                self._window.reproject(self.bank, flt.biases())
                self._glitch_gate.reproject(self.bank, flt.biases())
        if (due and not cal.calibrating) or ended:
            self._design_glr()

    def _peak_uncertainty(self, w: np.ndarray) -> float:
        """compensation_uncertainty at the rate w (the fastest of the last window)."""
        k = self.config.window
        return k * self.errors.parity_uncertainty(w, k, 2)

    def _partial_epoch(self, stamp_ns: int, m: np.ndarray) -> StepResult:
        """An epoch with some active sensors silent (missing, NaN or infinite) or reading
        more than `max_rate` (non-physical: a corrupted value, never a rate).

        The tests and the compensation filter skip it (their window and estimates need every
        active sensor); the rate comes from the sensors that did report, if three or more
        span the space; a sensor silent for longer than `missing_timeout` (stamp time) is
        excluded as faulty: that needs no parity, so it works down to the last three.
        """
        gate = self.gate
        limit = gate.max_rate
        silent = gate.silent(m, self.active)
        if len(silent) == len(self.active):
            return self.reject(stamp_ns, "no usable reading from any sensor", "no_reading")
        self.sample += 1
        events: list[Event] = []
        gate.accept_partial(stamp_ns, silent, self.active)
        stale, secs, never = gate.stale(stamp_ns)
        if stale:
            self._emit(events, stamp_ns, ISOLATED, stale)
            self._exclude(stale, "never reported (check sensor_ids against the names of the "
                          "messages)" if never else
                          f"no finite, physical reading for {secs:.3g} s")
            self._refresh_states()
            self._lin = None
        dropping, k = gate.dropping_out(silent, self.sample, stamp_ns, self.active)
        if dropping:
            self._emit(events, stamp_ns, ISOLATED, dropping)
            self._exclude(dropping, f"silent in {k} of the last {gate.dropout_span} epochs")
            self._refresh_states()
            self._lin = None
        rate = cov = None
        reporting = tuple(i for i in self.active if abs(m[i]) <= limit)
        disagree = ""
        if 4 <= len(reporting) < len(self.active):
            disagree = self._test_reporting(reporting, m)
        if self.detected and self.config.withhold_rate_on_detection:
            # a detection on: only the sensors no explanation blames (consistent_sets)
            reporting = tuple(i for i in reporting if i not in self.episode.suspects) \
                if self._sets else ()
        if len(reporting) >= 3 and not disagree:
            rate, cov = self.partial.rate(reporting, m, self.filter, self.errors)
        who = ", ".join(self.sensor_ids[i] for i in silent) or "-"
        return StepResult(
            stamp_ns, self.sample, True, f"no finite, physical reading from {who}{disagree}",
            self._states_tuple,
            tuple(events), rate, cov, self.detected, self.mode, self.calibrating,
        )

    def _test_reporting(self, reporting: tuple[int, ...], m: np.ndarray) -> str:
        """The snapshot detection test on the gyros that did report (`ReportingSets.
        disagree`). With compensation its widening is the full active set's at this epoch's
        rate: the reporting set's parity space lies inside the active set's, so that bounds
        it."""
        flt = self.filter if len(self.active) >= 3 else None
        r = m[list(reporting)]
        if flt is None:
            return self.partial.disagree(reporting, r, 0.0)
        A = flt.effective_axes()[list(reporting)]
        r = r - flt.biases()[list(reporting)]
        unc = 0.0
        if self._lin is not None and self._lin.active == self.active:
            w = np.linalg.lstsq(A, r, rcond=None)[0]
            unc = self.errors.parity_uncertainty(w, 1, 0)
        return self.partial.disagree(reporting, r, unc, A)

    def _count_intermittent(self, d: Decision, stamp_ns: int, events: list[Event]) -> bool:
        """An epoch whose own test alone names one hypothesis (`EpisodeManager.
        intermittent_hit`); whether that isolated a sensor."""
        # consistent_sets: an isolation within an episode whose verdict suspects more than
        # it names leaves the episode going (the rest of a fault set may still be there)
        going = self._sets and self.episode.detected and self.verdict is not None and \
            d.isolated is not None and (bool(self.verdict.suspects.difference(d.isolated))
                                        or self._failures_left(d.isolated) > 0)
        act = self.episode.intermittent_hit(d, stamp_ns, self.calibrating,
                                            keep_episode=going)
        if going:
            self._spend(act)
        isolated = self._act(act, stamp_ns, events, " (intermittent)")
        if isolated and going:  # consistent_sets: the episode's test goes on without it
            self._reduced_verdict()
        return isolated

    def _manage(
        self, d: Decision, stamp_ns: int, events: list[Event], window_alarm: bool = True
    ) -> None:
        """The episode logic (`EpisodeManager.update`) and what it calls for."""
        self._act(self.episode.update(d, self.sample, self.active, window_alarm), stamp_ns,
                  events)

    def _act(self, act: EpisodeAction, stamp_ns: int, events: list[Event],
             how: str = "") -> bool:
        """Emit the events of an episode's action and manage the redundancy it calls for;
        whether it isolated a sensor."""
        if act is NOTHING:
            return False
        if act.detected:
            self._emit(events, stamp_ns, DETECTED, ())
        if act.isolated is not None:
            isolated = self._with_failed_groups(act.isolated)
            if isolated != act.isolated:
                how += " (its group had already lost a sensor)"
            self._emit(events, stamp_ns, ISOLATED, isolated)
            self._exclude(isolated, f"isolated by {self.config.detector}{how}")
        elif act.ambiguous is not None:
            self._emit(events, stamp_ns, AMBIGUOUS, act.ambiguous)
        if act.cleared:
            self.noise.episode_cleared()
        if act.suspects_changed:
            self._refresh_states()
        return act.isolated is not None

    def _refresh_states(self) -> None:
        suspects = self.episode.suspects
        for i in range(self.n):
            if self._states[i] != EXCLUDED:
                self._states[i] = SUSPECT if i in suspects else HEALTHY
        self._states_tuple = tuple(self._states)

    def reject(self, stamp_ns: int, reason: str, kind: str) -> StepResult:
        """Count an epoch that cannot be used (also for problems found before the engine)."""
        self.complete()
        self.sample += 1
        self.rejected[kind] = self.rejected.get(kind, 0) + 1
        return StepResult(
            stamp_ns, self.sample, False, reason, self._states_tuple, (), None, None,
            self.detected, self.mode, False, stream_stamp_ns=self.gate.last_stamp_ns or 0,
        )

    @property
    def calibrating(self) -> bool:
        """The start-up calibration is on (`Calibration`)."""
        return self.calibration.calibrating

    @property
    def calibrated_at(self) -> tuple[int, int] | None:
        """(stamp ns, sample) of the start-up calibration's end, None before."""
        return self.calibration.calibrated_at

    @property
    def relearning(self) -> bool:
        """Calibrating, or the motion has uncovered errors the filter had not observed (the
        compensation error at this epoch's rate more than doubles the detectable fault): the
        filter updates at every epoch, as while calibrating, to shorten that blind spell."""
        return self.calibration.calibrating or \
            self.compensation_uncertainty > RELEARN_UNCERTAINTY

    @property
    def widened(self) -> bool:
        """Calibrated, but the compensation error at this motion widens the detectable fault
        by more than WIDENED_MDF (a motion has uncovered errors the filter had not observed,
        or the errors are large against the noise at these rates): the FDI is less sensitive,
        and the summary diagnostic says so."""
        return not self.calibrating and self.mdf_widening > WIDENED_MDF

    @property
    def mdf_widening(self) -> float:
        """How much the compensation error widens the detectable fault now: the larger of
        the window test's factor and this epoch's (as if a window at this epoch's rate)."""
        return max(self.window_widening, math.sqrt(1.0 + self.compensation_uncertainty))

    # ------------------------------------------------------------------------- reporting
    def isolation_price(self) -> str:
        """What the consistent-sets rule costs this array in isolation delay (its worst
        separation of a sensor from the span of a pair, `isolability.pair_separation`), for
        the start-up log; '' where pairs are not in scope."""
        if not self._sets or self.mode != "double_isolation":
            return ""
        sep = pair_separation(potter(self.geometry.H[self._active_list]))
        return separation_text([self.sensor_ids[i] for i in self.active], sep) if sep else ""

    @property
    def states(self) -> tuple[str, ...]:
        return self._states_tuple

    @property
    def never_reported(self) -> list[str]:
        """Configured sensors that have not given one usable reading yet."""
        return self.gate.never_reported

    @property
    def last_stamp_ns(self) -> int | None:
        """The stamp of the last accepted epoch (None before the first)."""
        return self.gate.last_stamp_ns

    @property
    def missing(self) -> dict[str, int]:
        """Per sensor id, the epochs without a finite, physical reading."""
        return self.gate.missing

    @property
    def nonphysical(self) -> dict[str, int]:
        """Per sensor id, the epochs whose reading was finite but above max_rate."""
        return self.gate.nonphysical

    @property
    def partial_alarms(self) -> int:
        """Epochs with silent gyros whose reporting gyros' own test rejected: no rate."""
        return self.partial.alarms

    @property
    def gaps(self) -> int:
        """Accepted epochs that followed a gap longer than max_gap (the window restarted)."""
        return self.gate.gaps

    @property
    def excluded_ids(self) -> list[str]:
        return [self.sensor_ids[i] for i in self.excluded]

    def hypothesis_names(self) -> list[str]:
        """Names of the current bank's hypotheses: 'all' for detection, else excluded ids."""
        return [hypothesis_name(self.sensor_ids, h) for h in self.bank.hypotheses]

    def sensor_statistics(self) -> list[dict[str, float]]:
        """Per sensor: its leave-one-out statistic and threshold, and GLT's DFI (if any)."""
        out: list[dict[str, float]] = [{} for _ in range(self.n)]
        T = self.last_statistics
        bank = self._statistics_bank  # the bank they were computed on (not yet reduced by
        if T.size:                    # an exclusion they called for)
            for h_i, h in enumerate(bank.hypotheses):
                if len(h) == 1:
                    out[h[0]]["leave_out_statistic"] = float(T[h_i])
                    out[h[0]]["leave_out_threshold"] = float(bank.thresholds[h_i])
        if self.config.detector == "glt" and self.last_dfi.size:
            for j, i in enumerate(bank.active):
                out[i]["dfi"] = float(self.last_dfi[j])
        return out

    def _detection(self) -> tuple[float, float] | None:
        """The detector's last statistic and threshold (the GLR's for glr)."""
        if self._glr is not None:
            return None if self._glr.state is None else self._glr.state[:2]
        T = self.last_statistics
        return (float(T[0]), float(self._statistics_bank.thresholds[0])) if T.size else None

    def status(self) -> EngineStatus:
        """A snapshot of the state the diagnostics show (`outputs/reporting.py`)."""
        last = self.events[-1] if self.events else None
        noise = self.noise
        return EngineStatus(
            sensor_ids=self.sensor_ids,
            states=self._states_tuple,
            sensor_statistics=tuple(self.sensor_statistics()),
            exclusions={s: (sample, reason) for sample, sensors, reason in self.exclusion_log
                        for s in sensors},
            excluded_ids=tuple(self.excluded_ids),
            mode=self.mode,
            detected=self.detected,
            withholding=self.detected and self.config.withhold_rate_on_detection and
            not self._rate_from,
            rate_from=tuple(self.sensor_ids[i] for i in self._rate_from)
            if self.detected else (),
            sample=self.sample,
            last_event=last,
            never_reported=tuple(self.never_reported),
            compensation=self.filter is not None,
            calibrating=self.calibrating,
            calibrated_at=self.calibrated_at,
            compensation_uncertainty=self.compensation_uncertainty,
            mdf_widening=self.mdf_widening,
            widened=self.widened,
            noise_stddev=self.sigma,
            measured_noise_stddev=noise.measured,
            noise_mismatch=noise.text() if noise.mismatch else "",
            detection=self._detection(),
            rejected=dict(self.rejected),
            missing=dict(self.missing),
            nonphysical=dict(self.nonphysical),
            gaps=self.gaps,
            time_restarts=len(self.gate.restarts),
            lost=self.gate.lost,
            loss_share=self.gate.loss_share,
            grouped=self.config.group_index is not None,
        )

    def summary(self) -> dict[str, Any]:
        return {
            "sensor_ids": list(self.sensor_ids),
            "samples": self.sample + 1,
            "events": [e.to_json() for e in self.events],
            "excluded": self.excluded_ids,
            "mode": self.mode,
            "rejected": dict(sorted(self.rejected.items())),
            "compensation": self.filter is not None,
            "calibrating": self.calibrating,
            "calibrated": None if self.calibrated_at is None else {
                "stamp": self.calibrated_at[0] / 1e9, "sample": self.calibrated_at[1]},
            "non_physical": dict(sorted(self.nonphysical.items())),
            "noise_stddev": self.sigma,
            "measured_noise_stddev": self.noise.measured,
            "noise_warning": self.noise.warning,
            **({"time_restarts": len(self.gate.restarts)} if self.gate.restarts else {}),
            **({"lost_messages": self.gate.lost} if self.gate.lost else {}),
        }
