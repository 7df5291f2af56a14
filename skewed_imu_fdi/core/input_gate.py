"""The input gate: what the engine lets into an epoch, and what it counts of what it kept
out. It refuses an epoch with the wrong number of readings or a stamp that is not after
the last one, holds out one jump ahead until the next epoch confirms it, and tracks per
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


class InputGate:
    """Stamps, silent readings and their counts for an array of `sensor_ids`.

    Attributes:
        last_stamp_ns: the stamp of the last accepted epoch (None before the first).
        missing: per sensor id, the epochs without a finite, physical reading.
        nonphysical: per sensor id, those of them that were finite but above max_rate.
        gaps: the accepted epochs that came after a gap longer than max_gap.
    """

    def __init__(self, sensor_ids: Sequence[str], *, max_rate: float, max_gap: float,
                 missing_timeout: float, dropout_span: int) -> None:
        self.sensor_ids = tuple(sensor_ids)
        self.n = len(self.sensor_ids)
        self._shape = (self.n,)
        self.max_rate = max_rate
        self.max_gap_ns = int(max_gap * 1e9)
        self.missing_timeout_ns = int(missing_timeout * 1e9)
        self.dropout_span = dropout_span
        self.last_stamp_ns: int | None = None
        self.missing: dict[str, int] = {}
        self.nonphysical: dict[str, int] = {}
        self.gaps = 0
        self._jump_candidate: int | None = None  # the stamp of a jump ahead, to be confirmed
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
        if getattr(m, "shape", None) != self._shape and np.shape(m) != self._shape:
            return f"{np.size(m)} readings for {self.n} sensors", "wrong_length"
        if stamp_ns <= 0:
            return "stamp is zero or negative", "bad_stamp"
        last = self.last_stamp_ns
        if last is not None and stamp_ns <= last:
            kind = "duplicate_stamp" if stamp_ns == last else "stamp_backwards"
            return kind.replace("_", " "), kind
        if last is not None and stamp_ns - last > self.max_gap_ns:
            # A jump ahead by more than max_gap becomes the new time base only when the next
            # epoch follows it: one message stamped far in the future is an outlier, and must
            # not make every later epoch 'stamp backwards'.
            cand = self._jump_candidate
            if cand is None or not 0 < stamp_ns - cand <= self.max_gap_ns:
                self._jump_candidate = stamp_ns
                return (f"stamp {(stamp_ns - last) / 1e9:.6g} s ahead of the stream (kept out "
                        "unless the next epoch follows it)", "stamp_jump")
        self._jump_candidate = None
        # one test for both: NaN and ±inf compare False, and so does a non-physical reading
        if not (np.abs(m[active]) <= self.max_rate).all():
            return PARTIAL
        return GAP if self.accept(stamp_ns, active) else ACCEPTED

    def accept(self, stamp_ns: int, active: list[int]) -> bool:
        """Take an epoch with every active gyro reporting; whether it follows a gap longer
        than max_gap (the window then starts afresh)."""
        if not self.all_reported:
            self.reported[active] = True
            self.all_reported = bool(self.reported.all())
        gap = self.last_stamp_ns is not None and stamp_ns - self.last_stamp_ns > self.max_gap_ns
        self.last_stamp_ns = stamp_ns
        if self._missing_since:
            self._missing_since.clear()
        if gap:
            self.gaps += 1
        return gap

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
