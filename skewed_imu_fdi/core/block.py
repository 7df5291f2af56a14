"""The engine's block path: a stretch of quiet epochs between the compensation filter's
updates run through the same stages as epoch by epoch, each called over the whole stretch
at once (the input gate's `accept_many`, the bank's `statistics_many`, the window's
`sums_after` and `push_many`, the compensation error's `parity_uncertainty_many`, the
GLR's `statistics_after`, the glitch gate's `push_quiet`, the noise monitor's
`push_many`). A stretch is cut before the first epoch any test alarms at; that epoch goes
through `FdiEngine.step_array`. The results equal epoch-by-epoch processing to rounding
(test_block.py)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from .decision import NO_DECISION
from .parity_tests import Tested
from .results import QuietRun

if TYPE_CHECKING:
    from .engine import FdiEngine

#: the most epochs a quiet run holds, and the most parity values (epochs × stacked rows) it
#: holds at once: its work arrays stay in the cache
BULK_RUN = 2048
BULK_MIN = 64
BULK_VALUES = 65_536


class Stretch:
    """A stretch of admitted epochs tried at once: its stamps S and readings Mb, stacked
    parity values Z, rates W and their λ (unc), each epoch's own statistics T1; what the
    glitch gate held before it (held) and releases to the window (Xz, Xw: the epochs in the
    order they join it, `released` of them after each epoch), the window's k, mean zbar, λ
    (unc_w) and statistics T per epoch; the λ caches before and the calls that changed
    them (for `CompensationError.restore_cache`); b epochs left. With the GLR, Xw and Xz
    are its cumulative sums, k its lags and glr its statistic per epoch."""

    __slots__ = ("S", "Mb", "Z", "held", "W", "unc", "T1", "b", "released", "Xz", "Xw", "k",
                 "zbar", "unc_w", "T", "cache0", "cache1", "glr")

    def __init__(self, S: np.ndarray, Mb: np.ndarray, Z: np.ndarray, held: list) -> None:
        self.S, self.Mb, self.Z, self.held = S, Mb, Z, held
        self.W: np.ndarray | None = None
        self.unc: np.ndarray | None = None
        self.Xw: np.ndarray | None = None
        self.cache1: tuple[Any, list] | None = None


class BlockPath:
    """Quiet runs of one engine (`FdiEngine.step_block`): how long the next may be, and
    the stages' state after it."""

    def __init__(self, engine: FdiEngine) -> None:
        self._engine = engine
        self._next = BULK_RUN  # the length of the next quiet run to try

    def ready(self) -> int:
        """How many epochs from now on may be processed in bulk (0: the next one goes
        through `step_array`): quiet (no detection, MVT or GLT, no alarm held in the glitch
        gate), calibrated, the window started, the input stream settled, and until the
        filter's next update."""
        eng = self._engine
        tests, red, comp = eng.tests, eng.redundancy, eng.compensation
        glr = tests.glr
        if eng.episode.detected or not red.bank.n_rows or not tests.held or \
                not tests.glitch.quiet or eng.flags.per_direction:
            return 0  # (per-direction widening: epoch by epoch only)
        gate = eng.gate
        if gate.last_stamp_ns is None or gate.holding:
            return 0
        if glr is not None:  # its statistic holds every direction × grid lag per epoch
            cap = max(BULK_MIN, 4 * BULK_VALUES // glr.detector.directions.shape[1]
                      // glr.detector.lags.size)
        else:
            cap = max(BULK_MIN, min(BULK_RUN, BULK_VALUES // red.bank.n_rows))
        if comp.filter is None:
            return cap
        lin = comp.lin
        if len(red.active) < 3 or comp.relearning or lin is None or \
                lin.active != red.active or comp.errors.active != lin.active:
            return 0
        return min(cap, max(0, comp.next_update - eng.sample - 1))

    def run(self, stamps: np.ndarray, M: np.ndarray, start: int, stop: int, full: bool,
            ready: int) -> tuple[QuietRun | None, Tested | None, bool]:
        """The longest run of epochs from `start` (before `stop`, at most `ready`) that
        `step_array` would pass as quiet, processed at once; the tests' state it leaves;
        and whether the epoch after it must go through `step_array` (it is not quiet, or
        the run could not start). With `full`, every hypothesis' statistics at every
        epoch; else the detection test's alone, and every hypothesis' at the run's last
        epoch (the engine's state).

        Three steps: this epoch's tests (`_snapshot`), the window's (`_window`) or the
        GLR's (`_glr`), each cutting the run at its first alarm; then the state the run
        leaves (`_commit`)."""
        asked = min(stop - start, ready, self._next)
        if asked <= 0:
            return None, None, True
        S, Mb = stamps[start : start + asked], M[start : start + asked]
        b = self._admitted(S, Mb)
        st = self._snapshot(S[:b], Mb[:b], full) if b else None
        if st is not None:
            b = self._window(st, full) if self._engine.tests.glr is None else \
                self._glr(st, full)
        # a run cut short: the next one is tried at twice its length (not all of BULK_RUN,
        # most of which would be computed in vain if alarms come often)
        self._next = min(BULK_RUN, 2 * self._next) if b == asked else max(BULK_MIN, 2 * b)
        errors = self._engine.compensation.errors
        if st is not None and errors is not None:  # the λ caches as the run left them
            errors.restore_cache(0, st.cache0[0], st.cache0[1], b)
            if st.cache1 is not None:
                errors.restore_cache(1, st.cache1[0], st.cache1[1], b)
        if not b or st is None:
            return None, None, True
        run, tested = self._commit(st, b, full)
        # cut short of `stop`, the next epoch is not quiet (or the filter updates at it)
        return run, tested, start + b < stop

    def _admitted(self, S: np.ndarray, Mb: np.ndarray) -> int:
        """How many of these epochs in a row the input gate passes as they are: stamps after
        the last by at most max_gap, every active reading finite and physical."""
        gate = self._engine.gate
        prev = np.empty(S.shape[0], dtype=np.int64)
        prev[0] = gate.last_stamp_ns
        prev[1:] = S[:-1]
        dt = S - prev
        ok = (dt > 0) & (dt <= gate.max_gap_ns) & \
            (np.abs(Mb[:, self._engine.redundancy.active_list]) <= gate.max_rate).all(axis=1)
        return S.shape[0] if ok.all() else int(np.argmin(ok))

    def _snapshot(self, S: np.ndarray, Mb: np.ndarray, full: bool) -> Stretch | None:
        """Each epoch's own tests (as `compensate` and the tests do them) over a stretch of
        admitted epochs, cut before the first that alarms (the glitch gate would hold it);
        None if that is the first."""
        eng = self._engine
        red, comp = eng.redundancy, eng.compensation
        act, bank, flt, errors = red.active_list, red.bank, comp.filter, comp.errors
        R = Mb[:, act] if flt is None else Mb[:, act] - flt.biases()[act]
        st = Stretch(S, Mb, R @ bank.effective.T, list(eng.tests.glitch.queue))
        if flt is not None:
            st.W = R @ comp.lin.A_pinv.T
            before = errors.cache(0)
            st.unc, calls = errors.parity_uncertainty_many(st.W, comp.unc_epochs, 0)
            st.cache0 = (before, calls)
        unc = 0.0 if st.unc is None else st.unc
        st.T1 = bank.statistics_many(st.Z, 1, eng.sigma, unc) if full else \
            bank.detection_statistics_many(st.Z[:, : red.dof0], 1, eng.sigma, unc)
        alarm = (st.T1[:, 0] if full else st.T1) > bank.thresholds[0]
        b = int(np.argmax(alarm)) if alarm.any() else S.shape[0]
        if b and st.W is not None and any(h.rate is None for h in st.held):
            b = 0  # the gate holds an epoch of before the filter ran
        st.b = b
        if not b and st.W is not None:
            errors.restore_cache(0, st.cache0[0], st.cache0[1], 0)
        return st if b else None

    def _window(self, st: Stretch, full: bool) -> int:
        """The window's tests after each epoch of the stretch (what the glitch gate releases
        to it, `SlidingWindow.sums_after`); how many epochs pass before the first that
        alarms."""
        eng = self._engine
        b, held, gg = st.b, st.held, eng.tests.glitch
        st.released = np.maximum(0, len(held) + np.arange(1, b + 1) - gg.g)
        n_rel = int(st.released[-1])
        new = slice(0, max(0, n_rel - len(held)))
        st.Xz = np.concatenate([
            np.array([h.parity for h in held[:n_rel]]).reshape(-1, st.Z.shape[1]), st.Z[new]])
        if st.W is not None:
            st.Xw = np.concatenate([np.array([h.rate for h in held[:n_rel]]).reshape(-1, 3),
                                    st.W[new]])
        Sz, Sw, counts = eng.tests.window.sums_after(st.Xz, st.Xw,
                                                     None if full else eng.redundancy.dof0)
        k = st.k = counts[st.released]
        zbar = st.zbar = Sz[st.released] / k[:, None]
        st.unc_w = np.zeros(b)
        if st.W is not None:
            errors = eng.compensation.errors
            before = errors.cache(1)
            unc_w, calls = errors.parity_uncertainty_many(Sw[st.released] / k[:, None], k, 1)
            st.cache1 = (before, calls)
            st.unc_w = unc_w + eng.compensation.calibration.staleness**2 / k
        bank = eng.redundancy.bank
        st.T = bank.statistics_many(zbar, k, eng.sigma, st.unc_w) if full else \
            bank.detection_statistics_many(zbar, k, eng.sigma, st.unc_w)
        alarm = (st.T[:, 0] if full else st.T) > bank.thresholds[0]
        return int(np.argmax(alarm)) if alarm.any() else b

    def _glr(self, st: Stretch, full: bool) -> int:
        """The GLR after each epoch of the stretch (`GlrDetector.statistics_after`, λ the
        running max of the compensation error); how many epochs pass before the first whose
        statistic exceeds the threshold (the GLR's quiet epoch: `decide_glr_epoch`)."""
        eng = self._engine
        b, glr = st.b, eng.tests.glr
        det = glr.detector
        st.released = np.maximum(0, len(st.held) + np.arange(1, b + 1) - eng.tests.glitch.g)
        samples = eng.sample + 1 + np.arange(b)
        if st.W is not None:
            staleness = eng.compensation.calibration.staleness**2 / eng.config.detection.window
            st.unc_w = glr.uncertainty_many(st.unc[:b] + staleness, samples)
        else:
            st.unc_w = np.zeros(b)
        stat, k, st.Xw, st.Xz = det.statistics_after(st.Z[:b], st.unc_w, eng.sigma)
        st.glr, st.k = stat, k
        if full:
            st.T = eng.redundancy.bank.statistics_many(det.mean_after(st.Xz, k), k, eng.sigma,
                                                       st.unc_w)
        alarm = stat > det.threshold
        return int(np.argmax(alarm)) if alarm.any() else b

    def _commit(self, st: Stretch, b: int, full: bool) -> tuple[QuietRun, Tested]:
        """The state the first b epochs of the stretch leave, as `step_array` of each would:
        the input gate, the noise monitor, the glitch gate and the window or the GLR; their
        result and the tests of the last of them."""
        eng = self._engine
        red, tests, sigma = eng.redundancy, eng.tests, eng.sigma
        bank, held, window = red.bank, st.held, tests.window
        eng.gate.accept_many(np.asarray(st.S[:b], dtype=np.int64), red.active_list)
        first = eng.sample + 1
        rows = st.Z[:b, : red.dof0]
        eng.noise.push_many(rows if st.unc is None else
                            rows[st.unc[:b] <= eng.noise.max_uncertainty], False)
        n_rel = int(st.released[b - 1])
        glr = None
        if tests.glr is None:
            n_new = max(0, n_rel - len(held))
            Xr = np.concatenate([
                np.array([h.readings for h in held[:n_rel]]).reshape(-1, eng.n),
                st.Mb[:n_new]])
            window.push_many(Xr, st.Xz[:n_rel], None if st.Xw is None else st.Xw[:n_rel])
        else:  # the GLR's sums (its glitch gate releases epochs to no window)
            glr = self._glr_commit(st, b, first)
        W = None if st.W is None else st.W[:b]
        tests.glitch.push_quiet(st.Mb[:b], st.Z[:b], W, n_rel)
        if full:
            snapshot, statistics = st.T1[b - 1], st.T[b - 1]
        else:
            snapshot = bank.statistics(st.Z[b - 1], 1, sigma,
                                       0.0 if st.unc is None else st.unc[b - 1])
            if tests.glr is None:
                statistics = bank.statistics(window.mean(), window.count, sigma,
                                             st.unc_w[b - 1])
            else:
                k = int(st.k[b - 1])
                statistics = bank.statistics(tests.glr.detector.mean(k), k, sigma,
                                             float(st.unc_w[b - 1]))
        dfi: np.ndarray | None = eng.tested.dfi
        shown_dfi = dfi
        if eng.config.detection.detector == "glt":  # its isolation functions, at every epoch
            dfi = self._dfi(st, b, full)
            shown_dfi = dfi if dfi.ndim == 1 else dfi[-1]
            dfi = dfi if full else None
        tested = Tested(NO_DECISION, None, None, True, statistics, snapshot, shown_dfi, bank,
                        math.sqrt(1.0 + st.k[b - 1] * st.unc_w[b - 1]))
        if W is None:
            solver = red.design.rate_solver
            rates = st.Mb[:b, red.active_list] @ solver.gain.T if solver.available else None
            covs = solver.covariance if solver.available else None
        else:
            rates, covs = W, eng.compensation.errors.rate_covariance_many(W)
        run = QuietRun(first, st.S[:b], rates, covs, st.T[:b] if full else None,
                       st.T1[:b] if full else None, red.states, red.mode, bank, dfi, glr,
                       (statistics, snapshot, tested.widening))
        return run, tested

    def _glr_commit(self, st: Stretch, b: int, first: int
                    ) -> tuple[np.ndarray, float, np.ndarray]:
        """The GLR stage after the first b epochs of the stretch (samples from `first`): its
        sums, λ's running max, its state; per epoch (G, h, k)."""
        eng = self._engine
        glr = eng.tests.glr
        det = glr.detector
        det.push_many(st.Mb[:b], st.Xw, st.Xz)
        if st.W is not None:
            staleness = eng.compensation.calibration.staleness**2 / eng.config.detection.window
            glr.uncertainty_many(st.unc[:b] + staleness, first + np.arange(b), commit=True)
        glr.state = (float(st.glr[b - 1]), det.threshold, int(st.k[b - 1]))
        return st.glr[:b], det.threshold, st.k[:b]

    def _dfi(self, st: Stretch, b: int, full: bool) -> np.ndarray:
        """GLT's DFI of the first b epochs of a quiet stretch as `decide_epoch` takes them:
        from each epoch's own parity values with the snapshot test, else from the window
        mean; per epoch (b × n_a) with `full`, else the last epoch's."""
        eng = self._engine
        bank = eng.redundancy.bank
        if eng.flags.snapshot:
            z, k = st.Z[:b], np.ones(b)
        else:
            z, k = st.zbar[:b], st.k[:b]
        if full:
            return bank.glt_dfi_many(z, k, eng.sigma)
        return bank.glt_dfi(z[b - 1], int(k[b - 1]), eng.sigma)
