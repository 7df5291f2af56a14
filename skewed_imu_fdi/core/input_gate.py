"""The input gate: what the engine lets into an epoch, and what it counts of what it kept
out. It refuses an epoch with the wrong number of readings or a stamp that is not after
the last one, holds out one jump ahead until the next epoch confirms it, takes a step back
that RESTART_EPOCHS epochs in a row confirm as a new time base (a driver restarted with
another clock, a bag looped under use_sim_time), and tracks per
gyro the readings that are silent (missing, NaN, infinite) or non-physical (above
`max_rate`), the gyros that never reported and the ones that keep dropping out.

It decides nothing about faults: the engine excludes what `stale` and `dropping_out` name.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

#: what `InputGate.admit` says of an epoch it does not refuse
ACCEPTED, GAP, PARTIAL = 0, 1, 2
#: epochs behind the stream, in a row and following each other, that restart the time base
RESTART_EPOCHS = 5
#: the input's period is the lower quartile of its first this many intervals
PERIOD_INTERVALS = 64
#: a share of lost messages over the last LOSS_SPAN_NS of stamps above this is a WARN
LOSS_WARNING = 0.01
LOSS_SPAN_NS = 1_000_000_000


class LossCounter:
    """Messages lost, counted from the stamps: an interval of about k periods (the lower
    quartile of the first PERIOD_INTERVALS) lost k − 1 (gaps above max_gap are counted as
    gaps, not here).

    Attributes
    ----------
    lost : int
        The messages lost so far.
    period_ns : int or None
        The input's period (None until PERIOD_INTERVALS intervals were seen).
    """

    def __init__(self) -> None:
        self.lost = 0
        self.period_ns: int | None = None
        self._intervals: list[int] = []
        self._recent: deque[tuple[int, int]] = deque()  # (stamp, lost before it), losses only

    def count(self, stamp_ns: int, dt: int) -> None:
        """The messages an interval of `dt` ns before `stamp_ns` lost, once the period is
        known (`count_many` for a block: the same counts)."""
        period = self.period_ns
        if period is None:
            self._learn_period([dt])
            return
        if dt > 1.5 * period:
            k = int(round(dt / period)) - 1
            if k > 0:
                self.lost += k
                self._recent.append((stamp_ns, k))

    def count_many(self, stamps: np.ndarray, dts: np.ndarray) -> None:
        """`count` of a block of epochs (their stamps and intervals, ns)."""
        if self.period_ns is None:
            need = PERIOD_INTERVALS - len(self._intervals)
            self._learn_period(dts[:need].tolist())
            stamps, dts = stamps[need:], dts[need:]
            if self.period_ns is None or not dts.size:
                return
        period = self.period_ns
        late = np.flatnonzero(dts > 1.5 * period)
        for j in late.tolist():
            k = int(round(int(dts[j]) / period)) - 1
            if k > 0:
                self.lost += k
                self._recent.append((int(stamps[j]), k))

    def _learn_period(self, dts: list[int]) -> None:
        self._intervals += dts
        if len(self._intervals) >= PERIOD_INTERVALS:
            # the lower quartile: robust to the jitter of the stamps, and to losses among
            # the first intervals (up to three in four of them)
            self.period_ns = int(np.percentile(self._intervals[:PERIOD_INTERVALS], 25))
            self._intervals = []

    def share(self, last: int | None) -> float:
        """The share of the messages expected over the second of stamps before `last` that
        were lost (0 until the period is known)."""
        recent = self._recent
        if not recent or last is None or self.period_ns is None:
            return 0.0
        while recent and recent[0][0] < last - LOSS_SPAN_NS:
            recent.popleft()
        lost = sum(k for _, k in recent)
        return lost / max(lost, LOSS_SPAN_NS / self.period_ns)


class InputGate:
    """Stamps, silent readings and their counts for an array of `sensor_ids`.

    Attributes:
        last_stamp_ns: the stamp of the last accepted epoch (None before the first).
        missing: per sensor id, the epochs without a finite, physical reading.
        nonphysical: per sensor id, those of them that were finite but above max_rate.
        gaps: the accepted epochs that came after a gap longer than max_gap.
        restarts: the time base's restarts, (last stamp before, first stamp after) each.
        losses: the messages lost, counted from the stamps (`LossCounter`).
    """

    def __init__(self, sensor_ids: Sequence[str], *, max_rate: float, max_gap: float,
                 missing_timeout: float, dropout_span: int) -> None:
        self.sensor_ids = tuple(sensor_ids)
        self.n = len(self.sensor_ids)
        self.max_rate = max_rate
        self.max_gap_ns = int(max_gap * 1e9)
        self.missing_timeout_ns = int(missing_timeout * 1e9)
        self.dropout_span = dropout_span
        self.last_stamp_ns: int | None = None
        self.missing: dict[str, int] = {}
        self.nonphysical: dict[str, int] = {}
        self.gaps = 0
        self._jump_candidate: int | None = None  # the stamp of a jump ahead, to be confirmed
        self._resuming = False  # the input paused on purpose: its next jump ahead is a gap
        self._back_run: list[int] = []  # stamps behind the stream that follow each other
        self.restarts: list[tuple[int, int]] = []
        self._restarted: tuple[int, int] | None = None  # this epoch's, for `take_restart`
        self.losses = LossCounter()
        self._missing_since: dict[int, int] = {}  # silent gyro -> stamp it fell silent at
        #: per gyro, its recent silent epochs (sample, stamp)
        self._dropouts: dict[int, deque[tuple[int, int]]] = {}
        #: which sensors ever gave a usable reading (a configured id that never does is
        #: most likely a wrong sensor_ids entry, not a fault)
        self.reported = np.zeros(self.n, dtype=bool)
        self.all_reported = False

    def admit(self, stamp_ns: int, m: np.ndarray, active: list[int]) -> tuple[str, str] | int:
        """One epoch through the gate. (reason, kind) for an epoch that cannot be used: a
        wrong number of readings, a stamp not positive or not after the last, an outlying
        jump ahead. PARTIAL when some active gyro is silent or non-physical (the caller then
        takes it with `accept_partial`). Else the epoch is taken (`accept`): ACCEPTED, or
        GAP when it follows a gap longer than max_gap."""
        shape = (self.n,)
        if getattr(m, "shape", None) != shape and np.shape(m) != shape:
            return f"{np.size(m)} readings for {self.n} sensors", "wrong_length"
        if stamp_ns <= 0:
            return "stamp is zero or negative", "bad_stamp"
        last = self.last_stamp_ns
        if last is not None and stamp_ns == last:
            return "duplicate stamp", "duplicate_stamp"
        if last is not None and stamp_ns < last:
            # A message stamped in the past is a late one (a few of them, out of order, in
            # a burst); RESTART_EPOCHS in a row, each a period or two after the one before
            # (max_gap until the period is known), say the clock itself went back: a new
            # time base.
            run = self._back_run
            period = self.losses.period_ns
            step = self.max_gap_ns if period is None else 2 * period
            if not run or not 0 < stamp_ns - run[-1] <= step:
                run.clear()
            run.append(stamp_ns)
            if len(run) < RESTART_EPOCHS:
                return (f"stamp {(last - stamp_ns) / 1e9:.6g} s behind the stream (kept out; "
                        f"{RESTART_EPOCHS} such epochs in a row that follow each other are "
                        "a clock that went back: the time base restarts)", "stamp_backwards")
            self._restart(last, run[0], stamp_ns)
            last = None
        self._back_run.clear()
        if last is not None and stamp_ns - last > self.max_gap_ns and not self._resuming:
            # A jump ahead by more than max_gap becomes the new time base only when the next
            # epoch follows it: one message stamped far in the future is an outlier, and must
            # not make every later epoch 'stamp backwards'.
            cand = self._jump_candidate
            if cand is None or not 0 < stamp_ns - cand <= self.max_gap_ns:
                self._jump_candidate = stamp_ns
                return (f"stamp {(stamp_ns - last) / 1e9:.6g} s ahead of the stream (kept out "
                        "unless the next epoch follows it)", "stamp_jump")
        self._jump_candidate = None
        self._resuming = False
        # one test for both: NaN and ±inf compare False, and so does a non-physical reading
        if not (np.abs(m[active]) <= self.max_rate).all():
            return PARTIAL
        return GAP if self.accept(stamp_ns, active) else ACCEPTED

    def _restart(self, last: int, first: int, stamp_ns: int) -> None:
        """A new time base, its first stamp `first`, taken at `stamp_ns`: the silences'
        timers restart with it (their stamps are of the old one), the dropout histories are
        forgotten."""
        self._back_run.clear()
        self._jump_candidate = None
        self.last_stamp_ns = None
        for i in self._missing_since:
            self._missing_since[i] = stamp_ns
        self._dropouts.clear()
        self.restarts.append((last, first))
        self._restarted = (last, first)

    def resume(self) -> None:
        """The input was paused on purpose (a lifecycle node deactivated): the first epoch
        after it, however far ahead, is taken as after a gap (the windows restart), not
        held out as an outlying jump."""
        self._resuming = True

    @property
    def holding(self) -> bool:
        """Whether a jump ahead is held out waiting for the next epoch to confirm it (that
        epoch goes alone)."""
        return self._jump_candidate is not None

    def forget_silence(self, sensors: Sequence[int]) -> None:
        """Forget the silence of `sensors` (readmitted or excluded by hand)."""
        for i in sensors:
            self._missing_since.pop(i, None)

    def take_restart(self) -> tuple[int, int] | None:
        """The time base's restart at the epoch just admitted (once), else None."""
        out, self._restarted = self._restarted, None
        return out

    def accept(self, stamp_ns: int, active: list[int]) -> bool:
        """Take an epoch with every active gyro reporting; whether it follows a gap longer
        than max_gap (the window then starts afresh)."""
        if not self.all_reported:
            self.reported[active] = True
            self.all_reported = bool(self.reported.all())
        gap = self.last_stamp_ns is not None and stamp_ns - self.last_stamp_ns > self.max_gap_ns
        if self.last_stamp_ns is not None and not gap:
            self.losses.count(stamp_ns, stamp_ns - self.last_stamp_ns)
        self.last_stamp_ns = stamp_ns
        if self._missing_since:
            self._missing_since.clear()
        if gap:
            self.gaps += 1
        return gap

    def accept_many(self, stamps: np.ndarray, active: list[int]) -> None:
        """`accept` of epochs in a row, every active gyro reporting, each after the last by
        at most max_gap (the engine's quiet runs)."""
        prev = np.empty(stamps.shape[0], dtype=np.int64)
        prev[0] = self.last_stamp_ns
        prev[1:] = stamps[:-1]
        self.losses.count_many(stamps, stamps - prev)
        self.last_stamp_ns = int(stamps[-1])
        self._back_run.clear()
        if not self.all_reported:
            self.reported[active] = True
            self.all_reported = bool(self.reported.all())
        self._missing_since.clear()

    @property
    def lost(self) -> int:
        """The messages lost, counted from the stamps (`LossCounter`)."""
        return self.losses.lost

    @property
    def loss_share(self) -> float:
        """The share of the messages expected over the last second of stamps that were
        lost (0 until the period is known)."""
        return self.losses.share(self.last_stamp_ns)

    def silent(self, m: np.ndarray, active: Sequence[int]) -> list[int]:
        """The active gyros without a finite, physical reading; counts the non-physical."""
        limit = self.max_rate
        silent = [i for i in active if not abs(m[i]) <= limit]
        for i in silent:
            if math.isfinite(m[i]):
                sid = self.sensor_ids[i]
                self.nonphysical[sid] = self.nonphysical.get(sid, 0) + 1
        return silent

    def accept_partial(self, stamp_ns: int, silent: list[int], active: Sequence[int]) -> None:
        """Take an epoch with the `silent` gyros out: count them, start their timeouts."""
        last = self.last_stamp_ns
        if last is not None and stamp_ns - last <= self.max_gap_ns:
            self.losses.count(stamp_ns, stamp_ns - last)
        self.last_stamp_ns = stamp_ns
        if not self.all_reported:
            self.reported[[i for i in active if i not in silent]] = True
            self.all_reported = bool(self.reported.all())
        for i in silent:
            sid = self.sensor_ids[i]
            self.missing[sid] = self.missing.get(sid, 0) + 1
            self._missing_since.setdefault(i, stamp_ns)
        for i in list(self._missing_since):
            if i not in silent:
                del self._missing_since[i]

    def stale(self, stamp_ns: int) -> tuple[tuple[int, ...], float, bool]:
        """The gyros silent for at least missing_timeout (stamp time), forgotten here; how
        long the first of them has been (s); whether none of them ever reported."""
        stale = tuple(sorted(i for i, t0 in self._missing_since.items()
                             if stamp_ns - t0 >= self.missing_timeout_ns))
        if not stale:
            return (), 0.0, False
        secs = (stamp_ns - min(self._missing_since[i] for i in stale)) / 1e9
        never = all(not self.reported[i] for i in stale)
        for i in stale:
            del self._missing_since[i]
        return stale, secs, never

    def dropping_out(self, silent: list[int], sample: int, stamp_ns: int,
                     active: Sequence[int]) -> tuple[tuple[int, ...], int]:
        """Gyros that keep dropping out: silent in more than half of the last `dropout_span`
        epochs, for longer than missing_timeout (forgotten here), and in how many epochs.
        Each dropout is short, so the timeout never runs out, yet such a gyro is too rarely
        there to be tested."""
        out = []
        span = self.dropout_span
        for i in silent:
            if i not in active:
                continue
            hist = self._dropouts.setdefault(i, deque())
            hist.append((sample, stamp_ns))
            while hist and hist[0][0] <= sample - span:
                hist.popleft()
            if len(hist) > span // 2 and stamp_ns - hist[0][1] >= self.missing_timeout_ns:
                out.append(i)
        if not out:
            return (), 0
        out.sort()
        count = len(self._dropouts[out[0]])
        for i in out:
            del self._dropouts[i]
        return tuple(out), count

    @property
    def never_reported(self) -> list[str]:
        """Configured sensors that have not given one usable reading yet."""
        if self.all_reported:
            return []
        return [sid for sid, ok in zip(self.sensor_ids, self.reported, strict=True) if not ok]


class FrameCheck:
    """The input's header.frame_id against the one expected (`expected`; '*' = any), and
    position/effort, which the FDI does not read: each returns the WARN to give, once per
    new frame and once for the unread fields, else ''."""

    def __init__(self, expected: str) -> None:
        self.expected = expected
        self._seen: set[str] = {expected}
        self._extra_said = False

    def frame(self, frame_id: str) -> str:
        if self.expected == "*" or frame_id in self._seen:
            return ""
        self._seen.add(frame_id)
        return (f"input in frame '{frame_id}', not '{self.expected}' (the frame of "
                "sensor_axes): its rates are read as if about those axes; set "
                "input_frame_id to the frame they are in, or '*'")

    def extra(self, position: int, effort: int) -> str:
        if self._extra_said or not (position or effort):
            return ""
        self._extra_said = True
        return (f"input carries position ({position}) and effort ({effort}) values: they are "
                "not read, the rates come from velocity only")

