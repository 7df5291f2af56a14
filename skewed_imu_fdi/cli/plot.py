"""plot: the paper's figures 1–4 for one run, from a bag written by `replay --output` or
`record`.

    plot BAG [--out FILE.png] [--truth BAG] [--xlim T0 T1]

Panels, all against time: the detection test (the window statistic, the snapshot one and
the threshold), the leave-one-out tests of eq. (12) and the leave-two-out tests of eq. (15),
one curve per hypothesis against its threshold (the paper's figures 1–4: the test blind to
the faulty sensors stays below, the others cross), GLT's isolation functions DFI_j where the
detector is GLT, and the reconfigured rate ``fdi/imu`` against the truth ``sim/truth`` where
the bag (or ``--truth BAG``, e.g. the input of `replay`) has it. Events (from
``fdi/statistics``) and fault onsets (from ``sim/faults``) are marked. The statistics come
from ``fdi/statistics``; write them at every epoch (``replay --statistics every_epoch``) for
smooth curves, at the diagnostics rate they are 10 points a second plus every event.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import first_paragraph
from ..io.bags import BagError, list_topics, read_messages, stamp_to_ns
from ..io.threads import one_blas_thread
from ..outputs.fdi_outputs import DFI_STATUS, TESTS_STATUS
from ..topics import FAULTS_TOPIC, IMU_TOPIC, STATISTICS_TOPIC, TRUTH_TOPIC
from .common import fail

PROG = "plot"


@dataclass
class Series:
    """One hypothesis' test over time (times in ns, NaN where it was not tested)."""

    stamps: list[int] = field(default_factory=list)
    statistic: list[float] = field(default_factory=list)
    snapshot: list[float] = field(default_factory=list)
    threshold: list[float] = field(default_factory=list)
    #: during a detection: the isolation test on the mean since the detection, and its
    #: look's threshold (NaN outside a detection)
    isolation: list[float] = field(default_factory=list)
    isolation_threshold: list[float] = field(default_factory=list)


@dataclass
class RunData:
    """What a bag says about one FDI run."""

    hypotheses: dict[str, Series] = field(default_factory=dict)
    dfi: dict[str, list[tuple[int, float]]] = field(default_factory=lambda: defaultdict(list))
    events: list[tuple[int, str]] = field(default_factory=list)
    rate: list[tuple[int, np.ndarray]] = field(default_factory=list)
    rate_stddev: list[np.ndarray] = field(default_factory=list)
    truth: list[tuple[int, np.ndarray]] = field(default_factory=list)
    fault_starts: dict[str, int] = field(default_factory=dict)
    detector: str = ""
    #: detector glr: (stamp, its statistic G, its threshold h) per epoch
    glr: list[tuple[int, float, float]] = field(default_factory=list)


def _topic(topics: dict[str, str], name: str) -> bool:
    return name in topics or "/" + name.lstrip("/") in topics


def _float(s: str) -> float:
    try:
        return float(s)
    except ValueError:
        return math.nan


def hypothesis_size(name: str) -> int:
    """0 for 'all', else the number of sensors the test leaves out ('without a+b' → 2)."""
    if name == "all":
        return 0
    return len(name.removeprefix("without ").split("+"))


def load_run(bag: Path, truth_bag: Path | None = None) -> RunData:
    """Read fdi/statistics, fdi/imu, sim/truth and sim/faults (those present)."""
    topics = list_topics(bag)
    hint = (f"write it with `replay --output OUT --statistics every_epoch` or record "
            f"{STATISTICS_TOPIC}")
    if not _topic(topics, STATISTICS_TOPIC):
        raise BagError(f"{bag} has no {STATISTICS_TOPIC} (topics: "
                       f"{', '.join(sorted(topics))}); {hint}")
    run = RunData()
    for _, _, msg in read_messages(bag, STATISTICS_TOPIC):
        stamp = stamp_to_ns(msg.header.stamp)
        for st in msg.status:
            name = st.name.split(": ", 1)[-1]
            values = {kv.key: kv.value for kv in st.values}
            if name == TESTS_STATUS:
                run.detector = values.get("detector", run.detector)
                if "glr statistic" in values:
                    run.glr.append((stamp, _float(values["glr statistic"]),
                                    _float(values["glr threshold"])))
                for ev in filter(None, values.get("events", "").split("; ")):
                    run.events.append((stamp, ev))
            elif name == DFI_STATUS:
                for sid, v in values.items():
                    run.dfi[sid].append((stamp, _float(v)))
            elif "statistic" in values:
                s = run.hypotheses.setdefault(name, Series())
                s.stamps.append(stamp)
                s.statistic.append(_float(values["statistic"]))
                s.snapshot.append(_float(values.get("snapshot statistic", "nan")))
                thr = _float(values.get("threshold", "nan"))
                if values.get("dof") == "0" or not math.isfinite(thr):
                    # no parity relation left (a hypothesis that cannot reject): not a test
                    s.statistic[-1] = s.snapshot[-1] = thr = math.nan
                s.threshold.append(thr)
                s.isolation.append(_float(values.get("isolation statistic", "nan")))
                s.isolation_threshold.append(_float(values.get("isolation threshold", "nan")))
    if not run.hypotheses:
        raise BagError(f"{bag}: {STATISTICS_TOPIC} holds no test statistics; {hint}")
    if _topic(topics, IMU_TOPIC):
        for _, _, msg in read_messages(bag, IMU_TOPIC):
            w = msg.angular_velocity
            run.rate.append((stamp_to_ns(msg.header.stamp), np.array([w.x, w.y, w.z])))
            cov = np.asarray(msg.angular_velocity_covariance, dtype=float).reshape(3, 3)
            run.rate_stddev.append(np.sqrt(np.maximum(np.diag(cov), 0.0)))
    for source in (bag, truth_bag):
        if source is None or run.truth:
            continue
        src_topics = topics if source == bag else list_topics(source)
        if _topic(src_topics, TRUTH_TOPIC):
            for _, _, msg in read_messages(source, TRUTH_TOPIC):
                w = msg.angular_velocity
                run.truth.append((stamp_to_ns(msg.header.stamp), np.array([w.x, w.y, w.z])))
        if _topic(src_topics, FAULTS_TOPIC) and not run.fault_starts:
            for _, _, msg in read_messages(source, FAULTS_TOPIC):
                for st in msg.status:
                    values = {kv.key: kv.value for kv in st.values}
                    if "start" in values:
                        run.fault_starts[st.hardware_id] = int(round(float(values["start"]) * 1e9))
    return run


def _break_gaps(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NaN between samples further apart than 1.5 typical periods (a line does not bridge
    the epochs where no rate was published)."""
    if t.size < 3:
        return t, y
    dt = np.diff(t)
    gaps = np.flatnonzero(dt > 1.5 * np.median(dt)) + 1
    return np.insert(t, gaps, np.nan), np.insert(y.astype(float), gaps, np.nan)


_OUTSIDE = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}
_TEST_LABELS = {0: "detection test (all sensors)", 1: "leave-one-out tests, eq. (12)",
                2: "leave-two-out tests, eq. (15)"}
_AXES = tuple(zip("xyz", ("tab:red", "tab:green", "tab:blue"), strict=True))
Times = Callable[[Sequence[int] | np.ndarray], np.ndarray]


def plot_run(
    run: RunData, out: Path, title: str = "", xlim: tuple[float, float] | None = None
) -> Path:
    """Write the figure (matplotlib, Agg backend) to `out`: one panel per size of the
    hypotheses' tests, GLT's DFI, the rate and its error against the truth, where the bag
    has them; the events and the fault starts marked on every panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stamps = [s for h in run.hypotheses.values() for s in h.stamps] + [s for s, _ in run.rate]
    if not stamps:
        raise BagError("the bag has no test statistics to plot")
    t0 = min(stamps)

    def t(ns: Sequence[int] | np.ndarray) -> np.ndarray:
        return (np.asarray(ns, dtype=np.int64) - t0) / 1e9

    by_size: dict[int, list[str]] = defaultdict(list)
    for name in run.hypotheses:
        by_size[hypothesis_size(name)].append(name)
    panels: list[str] = [f"tests{k}" for k in sorted(by_size)]
    if run.dfi:
        panels.append("dfi")
    if run.rate:
        panels.append("rate")
        if run.truth:
            panels.append("error")
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, 2.6 * len(panels)), sharex=True,
                             squeeze=False, layout="constrained")
    axes = axes[:, 0]
    for ax, panel in zip(axes, panels, strict=True):
        if panel.startswith("tests"):
            size = int(panel[5:])
            _tests_panel(ax, run, sorted(by_size[size]), size, t, plt.cm.tab20)
        elif panel == "dfi":
            _dfi_panel(ax, run, t)
        elif panel == "rate":
            _rate_panel(ax, run, t)
        else:
            _error_panel(ax, run, t)
        for stamp, _ in run.events:
            ax.axvline((stamp - t0) / 1e9, color="tab:red", lw=0.8, alpha=0.7)
        for stamp in run.fault_starts.values():
            ax.axvline((stamp - t0) / 1e9, color="tab:orange", lw=0.8, ls=":")
        ax.grid(True, which="both", alpha=0.25)
    _annotate(axes[0], run, t0)
    axes[-1].set_xlabel(f"time (s) since {t0 / 1e9:.3f}")
    if xlim is not None:
        axes[-1].set_xlim(*xlim)
    if title:
        fig.suptitle(title, fontsize=10)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return out


def _tests_panel(ax: Any, run: RunData, names: list[str], size: int, t: Times,
                 colormap: Any) -> None:
    """The tests of the hypotheses that leave `size` sensors out, with their thresholds;
    the hypothesis that leaves out the faulty sensors (blind to them) in black."""
    faulty = "without " + "+".join(sorted(run.fault_starts)) if run.fault_starts else ""
    thr_t: list[int] = []
    thr_v: list[float] = []
    colors = colormap(np.linspace(0.0, 1.0, 20))
    for c, name in enumerate(names):
        s = run.hypotheses[name]
        blind = name == faulty
        ax.semilogy(t(s.stamps), np.maximum(s.statistic, 1e-3), lw=2.2 if blind else 1,
                    color="k" if blind else colors[c % 20],
                    marker="." if len(s.stamps) < 200 else None, ms=3,
                    label=name + (" (blind to the faults)" if blind else ""))
        if size and np.isfinite(s.isolation).any():  # the isolation test, dotted
            ax.semilogy(t(s.stamps), np.maximum(s.isolation, 1e-3), ":",
                        lw=1.6 if blind else 0.8, color="k" if blind else colors[c % 20])
        if size == 0:
            ax.semilogy(t(s.stamps), np.maximum(s.snapshot, 1e-3), lw=0.6, color="0.6",
                        label="snapshot (k = 1)")
            if run.glr:  # in the same χ² units: 2 G, its threshold 2 h
                g_t = t([p[0] for p in run.glr])
                ax.semilogy(g_t, np.maximum([2 * p[1] for p in run.glr], 1e-3), lw=1.2,
                            color="tab:purple", label="GLR 2G (max over change times)")
                ax.step(g_t, [2 * p[2] for p in run.glr], ":", color="tab:purple", lw=1,
                        where="post", label="GLR threshold 2h")
        thr_t += s.stamps
        thr_v += s.threshold
    order = np.argsort(thr_t, kind="stable")
    ax.step(t(np.asarray(thr_t)[order]), np.asarray(thr_v)[order], "k--", lw=1,
            where="post", label="threshold")
    ax.set_ylabel("k‖P_S r̄‖²/σ²")
    ax.set_title(_TEST_LABELS.get(size, f"leave-{size}-out tests") + f" ({run.detector})",
                 fontsize=9)
    ax.legend(fontsize=6, ncol=max(1, len(names) // 9 + 1), **_OUTSIDE)


def _dfi_panel(ax: Any, run: RunData, t: Times) -> None:
    for sid in sorted(run.dfi):
        pts = run.dfi[sid]
        ax.semilogy(t([p[0] for p in pts]), np.maximum([p[1] for p in pts], 1e-3),
                    lw=1, label=f"DFI {sid}")
    ax.set_ylabel("DFI_j")
    ax.set_title("GLT isolation functions DFI_j = k (v_jᵀp̄)²/(σ² v_jᵀv_j)", fontsize=9)
    ax.legend(fontsize=6, **_OUTSIDE)


def _rate_panel(ax: Any, run: RunData, t: Times) -> None:
    ts = t([s for s, _ in run.rate])
    w = np.array([v for _, v in run.rate])
    for i, (axis, c) in enumerate(_AXES):
        ax.plot(ts, w[:, i], ".", ms=1.5, color=c, label=f"fdi/imu ω_{axis}")
    if run.truth:
        tt = t([s for s, _ in run.truth])
        wt = np.array([v for _, v in run.truth])
        for i in range(3):
            ax.plot(tt, wt[:, i], "k-", lw=0.8, label="truth" if i == 0 else None)
    ax.set_ylabel("rad/s")
    ax.set_title("reconfigured rate" + (" against the truth (sim/truth)" if run.truth
                                        else " (no sim/truth in the bag)"), fontsize=9)
    ax.legend(fontsize=6, markerscale=5, **_OUTSIDE)


def _error_panel(ax: Any, run: RunData, t: Times) -> None:
    truth = dict(run.truth)
    keep = [i for i, (s, _) in enumerate(run.rate) if s in truth]
    ts = t([run.rate[i][0] for i in keep])
    err = np.array([run.rate[i][1] - truth[run.rate[i][0]] for i in keep]).reshape(-1, 3)
    sd = np.array([run.rate_stddev[i] for i in keep]).reshape(-1, 3)
    for i, (axis, c) in enumerate(_AXES):
        ax.plot(ts, err[:, i], ".", ms=1.5, color=c, label=f"error ω_{axis}")
        tg, sg = _break_gaps(ts, 3 * sd[:, i])
        ax.plot(tg, sg, "-", lw=0.6, color=c, alpha=0.6)
        ax.plot(tg, -sg, "-", lw=0.6, color=c, alpha=0.6,
                label="± 3σ (covariance)" if i == 0 else None)
    ax.set_ylabel("rad/s")
    ax.set_title("reconfigured rate minus truth, with its covariance", fontsize=9)
    ax.legend(fontsize=6, markerscale=5, **_OUTSIDE)


def _annotate(top: Any, run: RunData, t0: int) -> None:
    """The events and the fault starts written along the top panel."""
    for stamp, text in run.events:
        top.annotate(text, ((stamp - t0) / 1e9, 1.0), xycoords=("data", "axes fraction"),
                     rotation=90, fontsize=6, va="top", ha="right", color="tab:red")
    starts: dict[int, list[str]] = defaultdict(list)
    for sid, stamp in sorted(run.fault_starts.items()):
        starts[stamp].append(sid)
    for stamp, sids in starts.items():
        top.annotate(f"{', '.join(sids)} fail{'s' if len(sids) == 1 else ''}",
                     ((stamp - t0) / 1e9, 0.0),
                     xycoords=("data", "axes fraction"), rotation=90, fontsize=6, va="bottom",
                     ha="right", color="tab:orange")


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("bag", type=Path, help="bag with fdi/statistics (replay --output, record)")
    ap.add_argument("--out", type=Path, help="PNG to write (default: BAG_NAME.png beside it)")
    ap.add_argument("--truth", type=Path,
                    help="bag with sim/truth and sim/faults if BAG has none (replay's input)")
    ap.add_argument("--xlim", type=float, nargs=2, metavar=("T0", "T1"),
                    help="time range to show, s since the first message")
    args = ap.parse_args(argv)
    out = args.out or args.bag.with_name(args.bag.name.removesuffix(".mcap") + ".png")
    try:
        run = load_run(args.bag, args.truth)
        plot_run(run, out, title=str(args.bag.name), xlim=args.xlim)
    except (BagError, OSError) as exc:
        fail(PROG, str(exc))
    print(f"{PROG}: wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
