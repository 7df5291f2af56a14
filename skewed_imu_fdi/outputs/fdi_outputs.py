"""The FDI's outputs for one epoch, shared by `fdi_node` (publishing) and `replay` (writing a
bag), so that a live run and a replayed bag emit the same messages, byte for byte.

Per engine result: the reconfigured rate as ``sensor_msgs/Imu`` on ``fdi/imu`` whenever the
engine gives one, and ``/diagnostics`` when the :class:`~.reporting.DiagnosticsSchedule` says
so (every period of stamp time, and at once on an event).

The test statistics go to ``fdi/statistics`` (``diagnostic_msgs/DiagnosticArray``, see
:func:`statistics_message`): never (``statistics="off"``, the default, so that a sink without
a publisher for it is not handed messages it cannot route), with the diagnostics (``"diagnostics"``:
their rate plus every event) or at every accepted epoch (``"every_epoch"``, for plots; it
costs throughput).

A *sink* is what :class:`~..io.bags.BagWriter` is: ``write(topic, stamp_ns, message)`` for a
`rosbags` message and, where it has them, the faster ``write_imu(topic, stamp_ns, frame_id,
rate, covariance)`` that makes the same bytes without building the message and
``write_raw(topic, stamp_ns, cdr_bytes)`` for messages already serialized (fdi/statistics).
fdi_node's sink publishes instead of writing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ..core.decision import HypothesisBank, hypothesis_name
from ..core.engine import FdiConfig, FdiEngine
from ..core.results import EngineStatus, QuietRun, StepResult
from ..core.status import Status
from ..io.bags import (
    DIAGNOSTIC_ARRAY_TYPE,
    FAST_CODECS,
    IMU_TYPE,
    diagnostic_array,
    encode_diagnostic_array,
    imu,
)
from ..topics import DIAGNOSTICS_TOPIC, IMU_TOPIC, STATISTICS_TOPIC
from .reporting import OK, WARN, DiagnosticsSchedule, diagnostic_statuses

#: (topic, type) of everything fdi_node and replay may emit
OUTPUT_TOPICS = (
    (IMU_TOPIC, IMU_TYPE),
    (DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY_TYPE),
    (STATISTICS_TOPIC, DIAGNOSTIC_ARRAY_TYPE),
)
#: when fdi/statistics is emitted: never, with the diagnostics, or at every accepted epoch
STATISTICS_MODES = ("off", "diagnostics", "every_epoch")


def output_topics(statistics: str = "off") -> tuple[tuple[str, str], ...]:
    """(topic, type) of what FdiOutputs emits with this statistics mode."""
    return tuple(t for t in OUTPUT_TOPICS if t[0] != STATISTICS_TOPIC or statistics != "off")


#: name of the first status of fdi/statistics (the array-wide values), after "NODE: "
TESTS_STATUS = "tests"
#: name of GLT's isolation-function status, after "NODE: "
DFI_STATUS = "glt dfi"


class Sink(Protocol):
    """Where the outputs go (a BagWriter, or fdi_node's publishers); an optional
    ``write_imu`` is used for the rate when present."""

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None: ...


def diagnostics_message(
    status: EngineStatus,
    config: FdiConfig,
    node_name: str,
    stamp_ns: int,
    *,
    stale: frozenset[int] = frozenset(),
    input_problem: str = "",
    hardware_prefix: str = "",
) -> Any:
    """``diagnostic_msgs/DiagnosticArray`` of an engine's status snapshot."""
    statuses = diagnostic_statuses(status, config, node_name, stale=stale,
                                   input_problem=input_problem,
                                   hardware_prefix=hardware_prefix)
    return diagnostic_array(stamp_ns, statuses)


def _g(x: float) -> str:
    return f"{x:.9g}"


class BankText:
    """The constant text of one hypothesis bank's statuses (names, kinds, thresholds)."""

    def __init__(self, config: FdiConfig, node_name: str, bank: HypothesisBank,
                 hardware_prefix: str = "") -> None:
        ids = config.sensor_ids
        self.frame = hardware_prefix + config.frame_id
        self.names = [f"{node_name}: {hypothesis_name(ids, h)}" for h in bank.hypotheses]
        kinds = ["detection" if not h else "leave-one-out" if len(h) == 1
                 else f"leave-{len(h)}-out" for h in bank.hypotheses]
        self.thresholds = [float(x) for x in bank.thresholds]
        # a hypothesis this redundancy mode does not test has no threshold (not inf)
        self.messages = [(f"{k} test accepts", f"{k} test rejects") if math.isfinite(t)
                         else (f"{k} test not run in {bank.mode}",) * 2
                         for k, t in zip(kinds, self.thresholds, strict=True)]
        self.hardware_ids = ["+".join(hardware_prefix + ids[j] for j in h)
                             for h in bank.hypotheses]
        self.threshold_text = [_g(x) if math.isfinite(x) else "" for x in self.thresholds]
        self.dof_text = [str(int(d)) for d in bank.dof]
        self.active = " ".join(ids[i] for i in bank.active)
        self.dfi_keys = [ids[a] for a in bank.active]
        self.summary_message = f"{len(bank.hypotheses)} hypotheses, detector "


def statistics_statuses(
    config: FdiConfig, node_name: str, res: StepResult, text: BankText | None = None,
    hardware_prefix: str = "",
) -> list[Status]:
    """The statuses of ``fdi/statistics`` for one accepted epoch, from its result and the
    engine's configuration (see :func:`statistics_message` for their meaning)."""
    assert res.bank is not None and res.statistics is not None, "an accepted epoch's result"
    if text is None:
        text = BankText(config, node_name, res.bank, hardware_prefix)
    T = res.statistics
    T1 = res.snapshot_statistics
    cfg = config
    events = "; ".join(f"{e.kind} {'+'.join(e.sensors)}".rstrip() for e in res.events)
    statuses: list[Status] = [Status(
        WARN if res.detected else OK, f"{node_name}: {TESTS_STATUS}",
        text.summary_message + cfg.detection.detector, text.frame,
        [("sample", str(res.sample)), ("detector", cfg.detection.detector),
         ("window", str(cfg.detection.window)),
         ("active sensors", text.active),
         ("calibrating", "true" if res.calibrating else "false"),
         ("fault detected", "true" if res.detected else "false"), ("events", events)]
        + ([] if res.glr is None else [("glr statistic", _g(res.glr[0])),
                                       ("glr threshold", _g(res.glr[1])),
                                       ("glr change lag", str(res.glr[2]))]),
    )]
    n = len(text.names)
    if T.size != n:
        return statuses
    t_list = T.tolist()
    t1_list = T1.tolist() if T1.size == n else [float("nan")] * n
    look = res.isolation if res.isolation is not None and \
        res.isolation.statistics.size == n else None
    for i in range(n):
        thr = text.thresholds[i]
        t, t1 = t_list[i], t1_list[i]
        rejected = t > thr or t1 > thr  # NaN compares False
        values = [("statistic", _g(t)), ("snapshot statistic", _g(t1)),
                  ("threshold", text.threshold_text[i]), ("dof", text.dof_text[i])]
        if look is not None and i:  # during a detection the isolation test decides
            rejected = not look.consistent[i]
            values += [("isolation statistic", _g(float(look.statistics[i]))),
                       ("isolation threshold", _g(float(look.thresholds[i]))
                        if math.isfinite(look.thresholds[i]) else ""),
                       ("isolation samples", str(look.samples)),
                       ("consistent", "true" if look.consistent[i] else "false")]
        statuses.append(Status(
            WARN if rejected else OK, text.names[i], text.messages[i][rejected],
            text.hardware_ids[i], values))
    dfi = res.dfi
    if cfg.detection.detector == "glt" and dfi is not None and dfi.size == len(text.dfi_keys):
        statuses.append(Status(OK, f"{node_name}: {DFI_STATUS}",
                         "GLT isolation functions DFI_j (largest: isolated)", text.frame,
                         [(k, _g(v)) for k, v in zip(text.dfi_keys, dfi.tolist(), strict=True)]))
    return statuses


def statistics_message(config: FdiConfig, node_name: str, res: StepResult) -> Any:
    """``fdi/statistics``: this epoch's test statistics, one status per hypothesis.

    Status 0, ``NODE: tests`` (hardware_id = frame): ``sample``, ``detector``, ``window``,
    ``active sensors`` (space separated), ``calibrating``, ``fault detected`` and ``events``
    (this epoch's, ``KIND SENSOR+SENSOR`` separated by ``; ``); with the GLR detector also
    ``glr statistic`` (G = max over the sensors and the change lags k of (u_jᵀ s)² /
    (2σ²k(1 + kλ))), ``glr threshold`` and ``glr change lag`` (the k of that maximum, over
    which the hypotheses' statistics below are then taken). Then per hypothesis S of the
    bank the statistics were computed with, ``NODE: all`` (detection) or ``NODE: without
    gyro_1`` / ``without gyro_1+gyro_4`` (leave-one-out / leave-two-out, eqs. (12), (15)),
    hardware_id the excluded ids joined by ``+`` (empty for detection), level OK when the test
    accepts and WARN when it rejects, values ``statistic`` (T_S = k‖P_S r̄‖²/σ² of the window
    mean, eq. (10) in χ² form), ``snapshot statistic`` (the same for this epoch alone, k = 1),
    ``threshold`` (the χ² quantile both are compared with), ``dof`` (0: no parity relation
    left, the test cannot reject). During a detection (isolation_rule consistent_sets) each
    hypothesis also has ``isolation statistic`` (T_S on the mean since the detection, at the
    isolation test's last look), ``isolation threshold`` (that look's), ``isolation samples``
    and ``consistent`` (``yes`` while the isolation test has not rejected it in the episode
    and it is in scope), and its level follows ``consistent``: the isolation decides on
    those (README, "Isolation that never blames a healthy gyro"). With the GLT detector a
    last status ``NODE: glt dfi`` holds
    DFI_j = k (v_jᵀp̄)²/(σ² v_jᵀv_j) per active sensor id.
    """
    return diagnostic_array(res.stamp_ns, statistics_statuses(config, node_name, res))


class FdiOutputs:
    """Turns each :class:`StepResult` into the messages of ``fdi/imu``, ``/diagnostics`` and
    (unless `statistics` is ``"off"``) ``fdi/statistics``: a pure function of the results
    and of the engine's status snapshots (:class:`EngineStatus`), given its configuration.

    Per epoch, in order: :meth:`publish` (the rate, and the statistics when they go out at
    every epoch), which says whether the diagnostics are due; then, if so, :meth:`report`
    with the engine's status (taken after a deferred filter update is complete).
    :func:`emit_epoch` does the three steps for an engine.
    """

    def __init__(
        self,
        config: FdiConfig,
        node_name: str,
        sink: Sink,
        diagnostics_rate: float = 10.0,
        statistics: str = "off",
        *,
        hardware_prefix: str = "",
        clock: Callable[[], int] | None = None,
    ) -> None:
        if statistics not in STATISTICS_MODES:
            raise ValueError(
                f"statistics is '{statistics}', expected one of: {', '.join(STATISTICS_MODES)}"
            )
        self.config = config
        self.node_name = node_name
        #: before every hardware_id (a node's namespace)
        self.hardware_prefix = hardware_prefix
        #: what stamps /diagnostics (a node's clock, ns; None or 0: the data's stamp)
        self.clock = clock
        self.sink = sink
        self.frame_id = config.frame_id
        self.schedule = DiagnosticsSchedule(diagnostics_rate)
        self.statistics_mode = statistics
        self._bank_text: dict[tuple[int, ...], BankText] = {}
        self._write_imu = getattr(sink, "write_imu", None)
        self._write_raw = getattr(sink, "write_raw", None) if FAST_CODECS else None

    def set_diagnostics_rate(self, rate_hz: float) -> None:
        """Change the period; the next epoch publishes at once."""
        self.schedule = DiagnosticsSchedule(rate_hz)

    def publish(self, res: StepResult) -> int | None:
        """Emit the epoch's rate (and, at every epoch, its statistics); returns the stamp
        the diagnostics are due at, or None when they are not."""
        if res.rate is not None and res.rate_covariance is not None:
            self.rate(res.stamp_ns, res.rate, res.rate_covariance)
        if self.statistics_mode == "every_epoch" and res.accepted:
            self.statistics(res)
        # a rejected epoch's stamp may be anything (negative, far ahead): the diagnostics
        # that report it carry the stream's time, the last accepted stamp
        stamp = res.stamp_ns if res.accepted else res.stream_stamp_ns
        return stamp if self.schedule.due(stamp, bool(res.events)) else None

    def publish_quiet(self, run: QuietRun) -> int | None:
        """:meth:`publish` of every epoch of a quiet run (`FdiEngine.step_block`): the rates
        encoded at once where the sink can (its ``write_imu_many``), the statistics of every
        epoch if they go out at every epoch; the stamp the diagnostics are due at (the run's
        last epoch, as the caller's blocks end where they fall due), or None."""
        if run.rates is not None and run.rate_covariances is not None:
            many = getattr(self.sink, "write_imu_many", None)
            if many is not None:
                many(IMU_TOPIC, run.stamps, self.frame_id, run.rates, run.rate_covariances)
            else:
                for res in run.results():
                    self.rate(res.stamp_ns, res.rate, res.rate_covariance)
        if self.statistics_mode == "every_epoch":
            for res in run.results():
                self.statistics(res)
        due = None
        for stamp in run.stamps.tolist():
            if self.schedule.due(stamp, False):
                due = stamp
        return due

    def report(self, res: StepResult, stamp_ns: int, status: EngineStatus, *,
               stale: frozenset[int] = frozenset()) -> None:
        """Emit the diagnostics due at `stamp_ns` (and the statistics that go with them).

        A rejected epoch's reason is shown in the array status (the per-kind counts of
        rejected epochs are always there)."""
        if self.statistics_mode == "diagnostics" and res.accepted:
            self.statistics(res)
        self.diagnostics(stamp_ns, status, stale=stale, input_problem=res.reason)

    def statistics(self, res: StepResult) -> None:
        """Emit one ``fdi/statistics`` message for an accepted epoch's result: CDR bytes
        through the sink's ``write_raw`` where it has one, else a `rosbags` message."""
        bank = res.bank
        assert bank is not None, "an accepted epoch's result"
        text = self._bank_text.get(bank.active)
        if text is None:
            text = self._bank_text[bank.active] = BankText(self.config, self.node_name, bank,
                                                            self.hardware_prefix)
        statuses = statistics_statuses(self.config, self.node_name, res, text)
        if self._write_raw is not None:
            self._write_raw(STATISTICS_TOPIC, res.stamp_ns,
                            encode_diagnostic_array(res.stamp_ns, statuses))
        else:
            self.sink.write(STATISTICS_TOPIC, res.stamp_ns, diagnostic_array(res.stamp_ns,
                                                                            statuses))

    def rate(self, stamp_ns: int, rate: np.ndarray, covariance: np.ndarray) -> None:
        """Emit one ``fdi/imu`` message."""
        if self._write_imu is not None:
            self._write_imu(IMU_TOPIC, stamp_ns, self.frame_id, rate, covariance.ravel())
        else:
            self.sink.write(IMU_TOPIC, stamp_ns, imu(stamp_ns, self.frame_id, rate,
                                                     covariance.ravel()))

    def diagnostics(
        self, stamp_ns: int, status: EngineStatus, *, stale: frozenset[int] = frozenset(),
        input_problem: str = "",
    ) -> None:
        """Emit diagnostics now (also outside the schedule: fdi_node's wall-clock timer),
        stamped with the clock when there is one (as diagnostic_updater stamps them; its
        0, a simulated clock before its first message, falls back to `stamp_ns`)."""
        if self.clock is not None:
            stamp_ns = self.clock() or stamp_ns
        prefix = self.hardware_prefix
        if self._write_raw is not None:  # CDR bytes at once, as for fdi/statistics
            statuses = diagnostic_statuses(status, self.config, self.node_name, stale=stale,
                                           input_problem=input_problem,
                                           hardware_prefix=prefix)
            self._write_raw(DIAGNOSTICS_TOPIC, stamp_ns,
                            encode_diagnostic_array(stamp_ns, statuses))
            return
        msg = diagnostics_message(status, self.config, self.node_name, stamp_ns, stale=stale,
                                  input_problem=input_problem, hardware_prefix=prefix)
        self.sink.write(DIAGNOSTICS_TOPIC, stamp_ns, msg)


def emit_epoch(engine: FdiEngine, outputs: FdiOutputs, res: StepResult, *,
               stale: frozenset[int] = frozenset()) -> bool:
    """One epoch's outputs for `engine`'s result `res`: the rate first, then the diagnostics
    if they are due, from the engine's status (which the engine gives after the filter
    update a deferred step left, `FdiEngine.step_array`'s `defer`); whether they were
    emitted."""
    due = outputs.publish(res)
    if due is None:
        return False
    outputs.report(res, due, engine.status(), stale=stale)
    return True
