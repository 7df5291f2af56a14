"""Latency histograms for fdi_node's own account of how late its rates are (pure Python).

fdi_node times every ``fdi/imu`` it publishes twice: from the input's ``header.stamp`` (the
sample time, when the driver stamps with the same clock; this includes the driver's and the
transport's delay) and from the moment the node took the message (its own processing). A
histogram with logarithmic bins keeps the percentiles of millions of epochs in a fixed,
small memory, at a cost of about a microsecond per epoch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

LO_S = 1e-6  # first bin edge, s: smaller latencies count in the first bin
HI_S = 100.0  # last bin edge, s: larger ones count in the last bin
PER_DECADE = 50  # bins per decade: 4.7 % wide, so a percentile is within 2.4 % of the truth


@dataclass
class LatencyMeter:
    """Counts of latencies in log-spaced bins, with their count, maximum and the number of
    negative ones (a stamp ahead of this clock: the two clocks disagree)."""

    counts: list[int] = field(
        default_factory=lambda: [0] * (round(math.log10(HI_S / LO_S) * PER_DECADE) + 1))
    count: int = 0
    max_s: float = 0.0
    ahead: int = 0

    def add(self, seconds: float) -> None:
        """Count one latency (s)."""
        self.count += 1
        if seconds > self.max_s:
            self.max_s = seconds
        if seconds <= LO_S:
            if seconds < 0.0:
                self.ahead += 1
            self.counts[0] += 1
            return
        i = int(math.log10(seconds / LO_S) * PER_DECADE) + 1
        self.counts[min(i, len(self.counts) - 1)] += 1

    def add_ns(self, nanoseconds: int) -> None:
        self.add(nanoseconds * 1e-9)

    def percentile(self, q: float) -> float:
        """The q-th percentile (0 < q <= 100), s: the geometric centre of its bin (the bin
        [0, LO_S] counts as LO_S, the last one, up to infinity, as the largest latency seen),
        never above the largest latency seen; NaN if empty."""
        if not self.count:
            return math.nan
        rank = q / 100.0 * self.count
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if c and seen >= rank:
                if i == 0:
                    return min(LO_S, max(self.max_s, 0.0))
                if i == len(self.counts) - 1:
                    return self.max_s
                centre = LO_S * 10.0 ** ((i - 0.5) / PER_DECADE)
                return min(centre, self.max_s)
        return self.max_s

    def merge(self, other: LatencyMeter) -> None:
        """Add another meter's counts to this one."""
        self.counts = [a + b for a, b in zip(self.counts, other.counts, strict=True)]
        self.count += other.count
        self.max_s = max(self.max_s, other.max_s)
        self.ahead += other.ahead

    def summary(self) -> dict[str, float | int]:
        """count, p50_ms, p99_ms, max_ms (and ahead, the negative ones), for JSON."""
        if not self.count:
            return {"count": 0}
        return {"count": self.count, "p50_ms": 1e3 * self.percentile(50.0),
                "p99_ms": 1e3 * self.percentile(99.0), "max_ms": 1e3 * self.max_s,
                "ahead": self.ahead}

    def text(self) -> str:
        """:func:`summary_text` of this meter."""
        return summary_text(self.summary())


def summary_text(summary: dict[str, float | int]) -> str:
    """'p50 0.41 ms, p99 0.93 ms, max 2.1 ms (1000 messages)' of a summary (count, p50_ms,
    p99_ms, max_ms: LatencyMeter.summary's, or the benchmarks' own), or 'none measured'."""
    if not summary.get("count"):
        return "none measured"
    return (f"p50 {summary['p50_ms']:.3g} ms, p99 {summary['p99_ms']:.3g} ms, max "
            f"{summary['max_ms']:.3g} ms ({summary['count']} messages)")


LATENCIES = ("stamp_to_publish", "take_to_publish", "stamp_to_take")
#: input stamped further than this from the node's clock (either way) is not sample time of
#: this clock (a bag republished with its old stamps, another machine's clock): its
#: latency from the stamp means nothing
FAR_S = 10.0
#: after far stamps, this many near ones in a row make the stamps this clock's again (a
#: bag republished, then live data)
NEAR_AGAIN = 200


class LatencyAccount:
    """fdi_node's three latencies of every epoch, since the last :meth:`roll` and in total:
    stamp to publication of its rate, take of the input to that publication (processing),
    and stamp to take (the input's share). Stamps count only if they are wall-clock time."""

    def __init__(self, wall_stamps: bool = True) -> None:
        self.wall_stamps = wall_stamps
        self.far = False  # the stamps were found far from this clock (and may come back)
        self._near = 0  # near stamps in a row since
        self.taken_ns = 0
        self.recent = {k: LatencyMeter() for k in LATENCIES}
        self.total = {k: LatencyMeter() for k in LATENCIES}

    def taken(self, stamp_ns: int, now_ns: int) -> float | None:
        """An input message was taken at `now_ns` (system clock). Returns how far its stamp
        is from that clock (s) when the stamps change sides: the first stamp FAR_S or more
        away (from then on only the processing is timed, and the stamp latencies measured
        so far are dropped), and the NEAR_AGAIN-th near one in a row after that (the stamps
        are this clock's again, and timed again)."""
        self.taken_ns = now_ns
        if not self.wall_stamps and not self.far:
            return None  # stamps on /clock: only the processing counts
        off = (now_ns - stamp_ns) * 1e-9
        if abs(off) >= FAR_S:
            self._near = 0
            if self.far:
                return None
            self.far, self.wall_stamps = True, False
            for meters in (self.recent, self.total):
                for k in ("stamp_to_take", "stamp_to_publish"):
                    meters[k] = LatencyMeter()
            return off
        if self.far:
            self._near += 1
            if self._near < NEAR_AGAIN:
                return None
            self.far, self.wall_stamps = False, True
            return off
        self.recent["stamp_to_take"].add_ns(now_ns - stamp_ns)
        return None

    def published(self, stamp_ns: int, now_ns: int) -> None:
        """The rate of the epoch last taken went out at `now_ns`."""
        if self.wall_stamps:
            self.recent["stamp_to_publish"].add_ns(now_ns - stamp_ns)
        self.recent["take_to_publish"].add_ns(now_ns - self.taken_ns)

    def roll(self) -> dict[str, LatencyMeter]:
        """The meters since the last call (added to the totals); new ones start."""
        recent, self.recent = self.recent, {k: LatencyMeter() for k in LATENCIES}
        for k, meter in recent.items():
            self.total[k].merge(meter)
        return recent

    def summary(self) -> dict[str, dict[str, float | int]]:
        """The totals (with the epochs since the last roll), for JSON."""
        self.roll()
        return {k: m.summary() for k, m in self.total.items()}


def latency_report(recent: dict[str, LatencyMeter], total: dict[str, LatencyMeter],
                   period: float) -> tuple[str, list[tuple[str, str]]]:
    """The latency status' message and values: how late the fdi/imu messages of the last
    `period` s went out (`recent`, from `LatencyAccount.roll`), from their stamps and from
    the node's taking of the input, and the same since the start (`total`)."""
    stamp, take = recent["stamp_to_publish"], recent["take_to_publish"]
    since = total["stamp_to_publish"]

    def ms(x: float) -> str:
        return f"{1e3 * x:.3f}"

    values: list[tuple[str, str]] = [("fdi/imu published", str(take.count)),
                                     ("period (s)", f"{period:.2f}")]
    for label, meter in (("stamp to publish", stamp), ("take to publish", take)):
        if meter.count:
            values += [(f"{label} p50 (ms)", ms(meter.percentile(50.0))),
                       (f"{label} p99 (ms)", ms(meter.percentile(99.0))),
                       (f"{label} max (ms)", ms(meter.max_s))]
    if since.count:
        values += [("since start: fdi/imu published", str(since.count)),
                   ("since start: stamp to publish p99 (ms)", ms(since.percentile(99.0))),
                   ("since start: stamp to publish max (ms)", ms(since.max_s)),
                   ("stamps ahead of this clock", str(since.ahead))]
    if not take.count:
        message = f"no fdi/imu in the last {period:.1f} s"
    elif stamp.count:
        message = (f"stamp to fdi/imu p99 {ms(stamp.percentile(99.0))} ms over the last "
                   f"{period:.1f} s")
    else:
        message = (f"take to fdi/imu p99 {ms(take.percentile(99.0))} ms over the last "
                   f"{period:.1f} s (the stamps are not this clock's time)")
    return message, values
