"""The FDI engine: one epoch in, one result out. `fdi_node` and `replay` both call exactly
`FdiEngine.step_array`, so a bag replayed offline and streamed live give identical results.

Per epoch, one pass through stages, each in its own module, each handing the next a value:

1. the input gate (`input_gate`): stamps, shapes, non-physical and silent readings;
2. the compensation (section 4, `compensation_stage`): residual readings and the rate, with
   the error its uncertainty adds (a :class:`~.compensation_stage.Compensation`);
3. the tests (`parity_tests`): every hypothesis' parity statistic of this epoch and of the
   window mean (eq. (10)) or the GLR's sums, widened by the compensation error;
4. the decision (`decision.decide_epoch`: GLT or MVT, eqs. (8)–(15)) and the episode
   (`episode`, and `set_isolation` for isolation_rule consistent_sets): detect, isolate,
   report ambiguity, clear (a :class:`~.parity_tests.Tested`);
5. the redundancy management (`redundancy`): exclude and latch isolated sensors, the
   parity design of the remaining set;
6. the rate from the healthy sensors (`reconfiguration`), and the filter update the
   epoch leaves pending, which the engine runs once the epoch's result is out.

`block` runs the same stages over a quiet stretch at once; `engine_report` says what the
state is (:class:`~.results.EngineStatus`). The only per-epoch channel out is the
:class:`~.results.StepResult`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from .block import BULK_RUN, BlockPath
from .compensation_stage import Compensation, CompensationStage
from .config import ConfigError
from .decision import NO_DECISION, HypothesisBank
from .engine_report import engine_status, engine_summary
from .fdi_config import FdiConfig
from .input_gate import ACCEPTED, GAP, PARTIAL, InputGate
from .management import Epoch, FaultManagement
from .noise import NoiseMonitor
from .parity_tests import ParityTests, Tested
from .partial import ReportingSets
from .partial_epoch import partial_epoch
from .rate_stage import epoch_rate
from .redundancy import Redundancy
from .results import BlockResult, EngineStatus, QuietRun, StepResult

__all__ = ["FdiConfig", "FdiEngine"]

#: above this factor on the detectable fault the summary diagnostic WARNs "less sensitive"
WIDENED_MDF = 1.5


class Flags(NamedTuple):
    """The settings the stages ask at every epoch, resolved once."""

    snapshot: bool  # two tests per hypothesis: the window's and this epoch's own
    alpha_split: float  # each test's share of the false-alarm probability
    per_direction: bool  # parity_widening per_direction
    sets: bool  # isolation_rule consistent_sets


class FdiEngine:
    """Fault detection, isolation and reconfiguration for one skewed gyro array.

    Attributes
    ----------
    config : FdiConfig
        The validated settings.
    sensor_ids : tuple of str
        The sensors, in configuration order.
    n, sigma : int, float
        The number of sensors and the noise σ (rad/s).
    flags : Flags
        The settings asked at every epoch.
    gate : InputGate
        Stamps, shapes, silent and non-physical readings.
    compensation : CompensationStage
        The compensation filter, its schedule and its error terms.
    tests : ParityTests
        The glitch gate, the window and the GLR.
    management : FaultManagement
        The decisions and what they call for: the episode, the isolation test, the
        exclusions and the events (also as `episode`, `sets` and `events`).
    redundancy : Redundancy
        The active set, its parity design, the states and the exclusions.
    partial : ReportingSets
        The tests and rates of epochs with some sensors silent.
    noise : NoiseMonitor
        σ measured from the parity residual, against noise_stddev.
    tested : Tested
        The last epoch's tests (what the status shows).
    sample, rejected : int, dict of str to int
        The last epoch's sample number; the refused epochs by kind.
    block : BlockPath
        The quiet runs of `step_block`.
    """

    def __init__(self, config: FdiConfig) -> None:
        self.config = config
        self.sensor_ids = config.geometry.sensor_ids
        self.n = n = config.geometry.n
        self.sigma = config.model.noise_stddev
        snapshot = config.detection.snapshot_test and config.detection.window > 1
        sets = config.isolation.isolation_rule == "consistent_sets"
        self.flags = flags = Flags(snapshot, 0.5 if snapshot else 1.0,
                                   config.widening == "per_direction", sets)
        self.sample = -1
        self.rejected: dict[str, int] = {}
        glr_window = config.detection.glr_window if config.detection.detector == "glr" else None
        self.compensation = comp = CompensationStage(config, glr_window, flags.per_direction)
        inputs = config.inputs
        self.gate = InputGate(self.sensor_ids, max_rate=inputs.max_rate, max_gap=inputs.max_gap,
                              missing_timeout=inputs.missing_timeout,
                              dropout_span=max(config.detection.window, 20))
        self.partial = ReportingSets(
            config.geometry.H, config.model.noise_stddev,
            false_alarm_probability=config.detection.false_alarm_probability * flags.alpha_split,
            parity_design=config.parity.parity_design,
            misalignment_stddev=config.model.misalignment_stddev,
            scale_factor_stddev=config.model.scale_factor_stddev)
        self.noise = NoiseMonitor(config.model.noise_stddev)
        self.redundancy = red = Redundancy(config, flags.alpha_split)
        red.set_active(tuple(range(n)), comp.axes())
        self.tests = ParityTests(config, red.bank.n_rows)
        self.tests.design_glr(red.bank, comp.biases())
        self.management = FaultManagement(config, sets, snapshot, red, comp, self.tests,
                                          self.noise,
                                          comp.errors is not None or flags.per_direction)
        self.tested = Tested.none(red.bank)
        self.block = BlockPath(self)

    # ------------------------------------------------------------------ the stages' state
    geometry = property(lambda self: self.config.geometry)
    filter = property(lambda self: self.compensation.filter)
    bank = property(lambda self: self.redundancy.bank)
    active = property(lambda self: self.redundancy.active)
    excluded = property(lambda self: self.redundancy.excluded)
    exclusion_log = property(lambda self: self.redundancy.exclusion_log)
    mode = property(lambda self: self.redundancy.mode)
    states = property(lambda self: self.redundancy.states)
    calibrating = property(lambda self: self.compensation.calibration.calibrating)
    calibrated_at = property(lambda self: self.compensation.calibration.calibrated_at)
    episode = property(lambda self: self.management.episode)
    sets = property(lambda self: self.management.sets)
    events = property(lambda self: self.management.events)
    detected = property(lambda self: self.management.episode.detected)
    gaps = property(lambda self: self.gate.gaps)
    missing = property(lambda self: self.gate.missing)
    time_restarts = property(lambda self: len(self.gate.restarts))
    excluded_ids = property(lambda self: [self.sensor_ids[i] for i in self.excluded])

    @property
    def widened(self) -> bool:
        """Calibrated, but the compensation error at this motion widens the detectable fault
        by more than WIDENED_MDF: the FDI is less sensitive, and the diagnostics say so."""
        return not self.calibrating and self.mdf_widening > WIDENED_MDF

    @property
    def mdf_widening(self) -> float:
        """How much the compensation error widens the detectable fault now: the larger of
        the window test's factor and this epoch's (as if a window at this epoch's rate)."""
        return max(self.tested.widening, math.sqrt(1.0 + self.compensation.uncertainty))

    def status(self) -> EngineStatus:
        """The state the diagnostics show (`engine_report.engine_status`)."""
        self._settle()
        return engine_status(self)

    def summary(self) -> dict[str, Any]:
        """The run's summary (`engine_report.engine_summary`)."""
        self._settle()
        return engine_summary(self)

    def set_threshold_scale(self, scale: float) -> None:
        """threshold_scale from now on, on every bank (a threshold calibrated by Monte
        Carlo; evaluate's calibrated claim (c) runs the start-up without decisions, then
        tests at it)."""
        if not scale > 0.0:
            raise ConfigError(f"threshold_scale is {scale!r}, must be > 0")
        self.config = self.config.replaced(threshold_scale=float(scale))
        self.redundancy.set_threshold_scale(float(scale))

    # ------------------------------------------------------------------------ maintenance
    def exclude_by_hand(self, sensor_ids: Sequence[str]) -> list[str]:
        """Exclude these sensors now (maintenance), as an isolation would; the ids that
        were active and are now excluded. An open detection ends, as after an isolation:
        the sensors left are judged afresh (a fault among them is detected again). KeyError
        for an unknown id."""
        red = self.redundancy
        idx = tuple(sorted(red.indices(sensor_ids) & set(red.active)))
        if not idx:
            return []
        self._settle()
        self.management.exclude_by_hand(self.sample, idx)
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
        red = self.redundancy
        idx = sorted(red.indices(sensor_ids) & set(red.excluded))
        if not idx:
            return []
        self._settle()
        ids = self.management.readmit(self.sample, idx)
        self.gate.forget_silence(idx)  # their silence before counts no more
        return list(ids)

    # ------------------------------------------------------------------------------- step
    def readings_array(self, readings: Mapping[str, float]) -> np.ndarray:
        """Readings by sensor id → array in configuration order (NaN where missing)."""
        m = np.full(self.n, np.nan)
        ids = self.sensor_ids
        unknown = [k for k in readings if k not in ids]
        if unknown:
            raise KeyError(", ".join(sorted(map(str, unknown))))
        for k, v in readings.items():
            m[ids.index(k)] = v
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

        The stages: the input gate, the compensation (section 4), the tests (eqs.
        (8)–(15)) with the decision and the redundancy management, and the rate. The
        epoch's rate comes from the estimates before its own filter update (the update
        refines them for the next epochs). With `defer`, the engine runs that update when
        it is next asked anything (the next epoch, `status`, a maintenance call), so that a
        live caller can publish the rate first; the results are the same either way.
        """
        if self.compensation.pending is not None:
            self._settle()
        stamp_ns = int(stamp_ns)
        bank = self.redundancy.bank  # the hypotheses this epoch is tested on
        held = self._input_gate(stamp_ns, m)  # a refused or a partial epoch's result
        if held is not None:
            return held if not held.accepted else self._with_statistics(held, bank)
        at = Epoch(stamp_ns, self.sample, [])
        if self.redundancy.probation:
            self.management.watch_probation(at)
        red = self.redundancy
        comp = self.compensation.compensate(stamp_ns, m, red.active, red.active_list,
                                            self.sample)
        tested, looked = self._test(at, m, comp)
        self.tested = tested
        rate, cov = epoch_rate(self, stamp_ns, m, comp, tested)
        glr = self.tests.glr
        result = StepResult(
            stamp_ns, self.sample, True, "", red.states, tuple(at.events), rate, cov,
            self.management.episode.detected, red.mode,
            self.compensation.calibration.calibrating, tested.statistics,
            tested.snapshot_statistics, tested.dfi, bank,
            glr=None if glr is None else glr.state,
            isolation=self.management.sets.look if looked else None, decision=tested.decision,
            widening=tested.widening,
        )
        if not defer and self.compensation.pending is not None:
            self._settle()
        return result

    def step_block(self, stamps: np.ndarray | Sequence[int], readings: np.ndarray,
                   *, statistics: bool = True,
                   until: Callable[[StepResult], bool] | None = None,
                   max_run: int = BULK_RUN) -> BlockResult:
        """Process a block of epochs (`readings` B × n in configuration order, NaN for a
        missing reading; `stamps` in ns) for offline use: what `step_array` epoch by epoch
        gives, with the quiet stretches between the compensation filter's updates run
        through the stages at once (`block.BlockPath`); every other epoch goes through
        `step_array` itself. The results equal epoch-by-epoch processing to rounding
        (docs/architecture.md, 'Blocks'). Without `statistics`, the quiet runs carry no
        statistics per epoch (None: the caller does not want them), which saves most of
        their cost for large arrays. With `until`, it stops after the first epoch that goes
        through `step_array` and whose result `until` holds for (the block result then
        covers fewer epochs than given), so that the caller can see the engine's state of
        that epoch (in a quiet run, the states, the decision and the excluded sensors do not
        change)."""
        stamps = np.asarray(stamps, dtype=np.int64).reshape(-1)
        M = np.asarray(readings, dtype=float)
        pieces: list[QuietRun | StepResult] = []
        B = stamps.shape[0]
        if M.shape != (B, self.n):
            raise ValueError(f"readings of shape {M.shape} for {B} stamps of {self.n} sensors")
        i = 0
        while i < B:
            run, stepped = self._quiet(stamps, M, i, min(B, i + max_run), statistics)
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
        return self._quiet(stamps, readings, 0, stamps.shape[0], statistics)[0]

    def _quiet(self, stamps: np.ndarray, M: np.ndarray, start: int, stop: int,
               full: bool) -> tuple[QuietRun | None, bool]:
        self._settle()
        run, tested, stepped = self.block.run(stamps, M, start, stop, full, self.block.ready())
        if run is not None:
            self.sample += len(run)
            self.tested = tested
        return run, stepped

    def _settle(self) -> None:
        """Run the filter update the last epoch left (nothing if there is none), then what
        it asks of the tests: the windows afresh at the calibration's end, the parity design
        following the estimates."""
        comp = self.compensation
        if comp.pending is None:
            return
        red, tests = self.redundancy, self.tests
        redesign = comp.complete(self.sample, red.active, red.bank)
        if redesign.ended:
            tests.clear()  # residuals of unconverged estimates: start afresh
        calibrating = comp.calibration.calibrating
        if redesign.due:
            red.bank.set_effective_axes(redesign.axes)
            if not calibrating:
                # the window's residuals with the estimates its widening describes (the
                # window mean's error is then Φ(ω̄)(θ − θ̂) for one θ̂)
                tests.reproject(red.bank, redesign.biases)
        if (redesign.due and not calibrating) or redesign.ended:
            tests.design_glr(red.bank, redesign.biases)

    def _with_statistics(self, result: StepResult, bank: HypothesisBank) -> StepResult:
        """A partial epoch's result with the statistics it was tested with."""
        t = self.tested
        return dataclasses.replace(result, statistics=t.statistics,
                                   snapshot_statistics=t.snapshot_statistics, dfi=t.dfi,
                                   bank=bank, widening=t.widening)

    def _input_gate(self, stamp_ns: int, m: np.ndarray) -> StepResult | None:
        """The input gate: the result of an epoch that is refused (a bad shape or stamp, an
        outlying jump ahead) or has readings missing or non-physical; None to go on with an
        epoch every active sensor reported (counted; after a long gap the windows start
        afresh: data from before it says nothing about now)."""
        admitted = self.gate.admit(stamp_ns, m, self.redundancy.active_list)
        if self.gate.take_restart() is not None:
            # the clock went back and stayed: what was measured on the old time base
            # starts afresh (exclusions and estimates stay)
            self.tests.clear()
            if self.compensation.filter is not None:
                self.compensation.filter.last_stamp_ns = None
            self.episode.intermittent.clear()
        if admitted in (ACCEPTED, GAP):
            self.sample += 1
            if admitted == GAP:
                self.tests.clear()
            return None
        if admitted == PARTIAL:
            return partial_epoch(self, stamp_ns, m)
        return self.reject(stamp_ns, *admitted)

    def _test(self, at: Epoch, m: np.ndarray, comp: Compensation) -> tuple[Tested, bool]:
        """The tests: this epoch's and the window's statistics on every hypothesis, widened
        by the compensation error, the decision (GLT or MVT) and the redundancy management;
        and whether an isolation episode (consistent_sets) was on."""
        red, flags, prev = self.redundancy, self.flags, self.tested
        bank = red.bank
        windowed = not self.compensation.calibration.calibrating
        if not bank.n_rows:
            return Tested(NO_DECISION, None, None, windowed, np.zeros(0),
                          prev.snapshot_statistics, prev.dfi, prev.bank, 1.0), False
        unc, w = comp.uncertainty, comp.rate
        z = bank.project(comp.residuals[red.active_list])
        sigma = self.sigma
        if flags.per_direction:  # each direction widened by its own error variance
            if w is None:  # no filter: the least-squares rate the priors act at
                w = red.design.rate_solver.gain @ comp.residuals[red.active_list]
            unc = self.compensation.row_uncertainty(w, bank)
        # the same tests on this epoch alone catch a large fault at its first sample
        T1 = bank.statistics(z, 1, sigma, unc)
        unc0 = float(np.max(unc[: red.dof0])) if flags.per_direction else unc
        mgmt = self.management
        if windowed and unc0 <= self.noise.max_uncertainty:
            self.noise.push(z[: red.dof0], unc0, mgmt.episode.detected)
        tests = self.tests
        released = tests.glitch.push(m, z, w, bool(T1[0] > bank.thresholds[0]), self.sample)
        if flags.sets and mgmt.episode.detected and not mgmt.sets.test.spent:
            mgmt.sets.weigh(released, tests.glitch.released_samples,
                            mgmt.episode.detected_since, bank, sigma, mgmt.mean_uncertainty)
        if tests.glr is not None and not windowed:
            tests.glr.idle()  # calibrating: the start-up's residuals say nothing
            k, zbar, T, unc_w = 0, None, None, 0.0
        else:
            # the design's staleness adds to the compensation error, as for the window
            stale = self.compensation.calibration.staleness**2 / self.config.detection.window
            widen = windowed and (flags.per_direction or w is not None)
            k, zbar, T, unc_w = tests.window_test(
                bank, m, z, sigma, released, None if w is None else unc + stale, self.sample,
                self.compensation if widen else None)
        if not k:  # nothing has cleared the glitch gate yet
            zbar, T = np.zeros_like(z), np.zeros_like(T1)
            windowed = False
        decision, dfi, looked = mgmt.decide(at, z, zbar, k, T, T1, windowed, comp, w)
        widening = math.sqrt(1.0 + k * float(np.max(unc_w[: red.dof0], initial=0.0))
                             if isinstance(unc_w, np.ndarray) else 1.0 + k * unc_w)
        return Tested(decision, T, T1, windowed, T, T1, prev.dfi if dfi is None else dfi,
                      bank, widening), looked

    def reject(self, stamp_ns: int, reason: str, kind: str) -> StepResult:
        """Count an epoch that cannot be used (also for problems found before the engine)."""
        self._settle()
        self.sample += 1
        self.rejected[kind] = self.rejected.get(kind, 0) + 1
        red = self.redundancy
        return StepResult(
            stamp_ns, self.sample, False, reason, red.states, (), None, None,
            self.detected, red.mode, False, stream_stamp_ns=self.gate.last_stamp_ns or 0,
            widening=self.tested.widening,
        )
