"""The test window (eq. (10)) and the glitch gate in front of it.

`SlidingWindow` holds the last k epochs' stacked parity values z (k × rows), the raw
readings they came from (k × n, to recompute z with newer estimates or a new active set)
and the epochs' body rates (k × 3, whose mean is the rate the window mean's compensation
error is evaluated at); running sums give the mean in O(rows) per epoch.
`GlitchGate` holds each epoch back g epochs before it joins the window.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .decision import HypothesisBank


class SlidingWindow:
    """Sliding window of the stacked parity values, of the raw readings they came from
    (to recompute them with newer estimates) and of the epochs' body rates (the window-mean
    rate at which the compensation error of the window mean is evaluated)."""

    def __init__(self, k: int, n: int, rows: int) -> None:
        self.k = k
        self.r = np.zeros((k, n))
        self.z = np.zeros((k, rows))
        self.z_sum = np.zeros(rows)
        self.w = np.zeros((k, 3))
        self.w_sum = np.zeros(3)
        self.count = 0
        self.pos = 0
        self._since_resum = 0

    def push(self, r: np.ndarray, z: np.ndarray, w: np.ndarray | None) -> None:
        pos = self.pos
        if self.count == self.k:
            self.z_sum -= self.z[pos]
            if w is not None:
                self.w_sum -= self.w[pos]
        else:
            self.count += 1
        self.z_sum += z
        self.z[pos] = z
        self.r[pos] = r
        if w is not None:
            self.w_sum += w
            self.w[pos] = w
        self.pos = (pos + 1) % self.k
        self._since_resum += 1
        if self._since_resum >= 16 * self.k:  # bound the rounding drift of the running sum
            self._resum()

    def _chronological(self) -> np.ndarray:
        """The slots of the epochs held, oldest first."""
        if self.count == self.k:
            return (self.pos + np.arange(self.k)) % self.k
        return np.arange(self.count)

    def sums_after(self, z: np.ndarray, w: np.ndarray | None, columns: int | None = None
                   ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """What `push` of the rows of z (q × rows; w, q × 3, the rates or None) one after the
        other would leave, without pushing them: the running sums of the first `columns`
        rows (all: None) after 0, 1, ..., q pushes ((q+1) × columns, and (q+1) × 3 of the
        rates, or None) and the counts ((q+1),). Equal to the pushes' own to rounding
        (cumulative sums of what each push adds and drops)."""
        q = z.shape[0]
        c, k = self.count, self.k
        held = self._chronological()
        counts = np.minimum(k, c + np.arange(q + 1))
        # push u drops the item k places before it in time, [held; pushed][c + u − k], once
        # the window is full (from push u0 on)
        u0 = min(q, max(0, k - c))
        cols = slice(0, columns)

        def sums(held_rows: np.ndarray, new: np.ndarray, total: np.ndarray) -> np.ndarray:
            out = np.empty((q + 1, new.shape[1]))
            out[0] = total
            inc = out[1:]
            inc[...] = new
            if u0 < q:
                timeline = np.concatenate([held_rows, new[: q - k]]) if q > k else held_rows
                inc[u0:] -= timeline[c + u0 - k : c + q - k]
            np.cumsum(inc, axis=0, out=inc)
            inc += total
            return out

        Sz = sums(self.z[held, cols], z[:, cols], self.z_sum[cols])
        Sw = None if w is None else sums(self.w[held], w, self.w_sum)
        return Sz, Sw, counts

    def push_many(self, r: np.ndarray, z: np.ndarray, w: np.ndarray | None) -> None:
        """`push` of the rows of r, z (and w) one after the other, at once (the running sums
        equal the pushes' own to rounding)."""
        q = z.shape[0]
        if not q:
            return
        k, c = self.k, self.count
        # what leaves the window: the oldest held, then the oldest of these
        gone = max(0, c + q - k)
        held = self._chronological()
        old_held, old_new = held[: min(gone, c)], max(0, gone - c)
        self.z_sum = self.z_sum + (z.sum(axis=0) - self.z[old_held].sum(axis=0)
                                   - z[:old_new].sum(axis=0))
        if w is not None:
            self.w_sum = self.w_sum + (w.sum(axis=0) - self.w[old_held].sum(axis=0)
                                       - w[:old_new].sum(axis=0))
        last = slice(max(0, q - k), q)  # what is left of them in the window
        slots = (self.pos + np.arange(q)[last]) % k
        self.z[slots] = z[last]
        self.r[slots] = r[last]
        if w is not None:
            self.w[slots] = w[last]
        self.count = min(k, c + q)
        self.pos = (self.pos + q) % k
        self._since_resum += q
        if self._since_resum >= 16 * self.k:
            self._resum()

    def _resum(self) -> None:
        self._since_resum = 0
        used = self._used_slots()
        self.z_sum = self.z[used].sum(axis=0)
        self.w_sum = self.w[used].sum(axis=0)

    def mean(self) -> np.ndarray:
        return self.z_sum / self.count

    def mean_rate(self) -> np.ndarray:
        return self.w_sum / self.count

    def reproject(self, bank: HypothesisBank, offset: np.ndarray | None = None) -> None:
        """Recompute the stacked values from the stored readings less `offset` (the current
        bias estimates), for a new active set or newer estimates."""
        rows = bank.n_rows
        z = np.zeros((self.k, rows))
        if self.count:
            used = self._used_slots()
            r = self.r[used] if offset is None else self.r[used] - offset
            z[used] = r[:, list(bank.active)] @ bank.effective.T
        self.z = z
        self._resum()

    def _used_slots(self) -> np.ndarray:
        if self.count == self.k:
            return np.arange(self.k)
        return np.arange(self.count)  # filled from 0 before the first wrap

    def clear(self) -> None:
        self.count = 0
        self.pos = 0
        self.z_sum[:] = 0.0
        self.w_sum[:] = 0.0
        self._since_resum = 0


@dataclass(slots=True)
class _Run:
    """A run of consecutive epochs that alarm the snapshot test."""

    length: int = 0  # epochs in the run so far
    ended: bool = False  # a quiet epoch has followed it
    queued: int = 0  # of its epochs, those still held in the gate


@dataclass(slots=True)
class _Held:
    """An epoch held in the glitch gate: its readings, parity values, rate and run."""

    readings: np.ndarray
    parity: np.ndarray
    rate: np.ndarray | None
    run: int | None  # the run it belongs to, None for a quiet epoch
    sample: int = -1  # the engine's sample number (-1: not given)


class GlitchGate:
    """Holds each epoch back `g` epochs before it joins the window: a burst of at most g
    epochs that alarm the snapshot test, and that has ended by then, is a glitch and is left
    out, so it cannot set off the window test for the next k epochs. A fault that lasts
    longer joins in full. (The snapshot test itself sees every epoch at once.)"""

    def __init__(self, g: int) -> None:
        self.g = g
        self.queue: deque[_Held] = deque()
        self.runs: dict[int, _Run] = {}  # run id -> run
        self.current: int | None = None
        self._next = 0
        self.glitches = 0
        #: the ages (epochs before the latest) of the epochs of a glitch the last push found
        #: (all of them, at the release of its first epoch), for a detector that saw them
        #: at once (GLR)
        self.dropped: list[int] = []
        #: the sample numbers of the epochs the last push released, in order
        self.released_samples: list[int] = []

    def push(
        self, r: np.ndarray, z: np.ndarray, w: np.ndarray | None, alarm: bool,
        sample: int = -1
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
        """The epochs that leave the gate for the window, after this one came in (`sample`
        its number, for `released_samples`)."""
        if self.g <= 0:
            self.released_samples = [sample]
            return [(r, z, w)]
        run = None
        if alarm:
            if self.current is None:
                self.current, self._next = self._next, self._next + 1
                self.runs[self.current] = _Run()
            run = self.current
            self.runs[run].length += 1
            self.runs[run].queued += 1
        elif self.current is not None:
            self.runs[self.current].ended = True
            self.current = None
        self.queue.append(_Held(r, z, w, run, sample))
        out = []
        samples = self.released_samples = []
        dropped = self.dropped = [] if self.dropped else self.dropped
        while len(self.queue) > self.g:
            held = self.queue.popleft()
            if held.run is not None:
                info = self.runs[held.run]
                queued = info.queued
                info.queued = queued - 1
                if queued == 1 and info.ended:
                    del self.runs[held.run]
                if info.ended and info.length <= self.g:
                    if queued == info.length:  # count each glitch once, at its first epoch
                        self.glitches += 1
                        age = len(self.queue)  # of this epoch; the rest of the run follow
                        dropped.extend(range(age, age - info.length, -1))
                    continue
            out.append((held.readings, held.parity, held.rate))
            samples.append(held.sample)
        return out

    @property
    def quiet(self) -> bool:
        """No epoch of an alarm run is held: the held epochs all leave for the window."""
        return self.current is None and not self.runs

    def push_quiet(self, r: np.ndarray, z: np.ndarray, w: np.ndarray | None, count: int
                   ) -> None:
        """Hold the rows of r, z (and w) of epochs that do not alarm, after `count` held
        epochs have left for the window (the caller pushed those): what `push` of each of
        them would leave in the gate (`quiet` before and after)."""
        queue = self.queue
        held = len(queue)
        for _ in range(min(count, held)):
            queue.popleft()
        # of the new epochs, those that left too
        for e in range(min(max(0, count - held), r.shape[0]), r.shape[0]):
            queue.append(_Held(r[e].copy(), z[e].copy(), None if w is None else w[e].copy(),
                               None))
        self.dropped = []
        self.released_samples = []

    def reproject(self, bank: HypothesisBank, offset: np.ndarray | None = None) -> None:
        cols = list(bank.active)
        for held in self.queue:
            r = held.readings if offset is None else held.readings - offset
            held.parity = bank.effective @ r[cols]

    def clear(self) -> None:
        self.queue.clear()
        self.runs.clear()
        self.current = None
