"""replay: run a bag through the same FDI engine as fdi_node, offline: the same events,
fault states and rates as the live node gives for that input.

    replay INPUT_BAG --params-file PARAMS.yaml [--output OUT_BAG] [--events EVENTS.json]
           [--statistics off|diagnostics|every_epoch] [--per-epoch]

Exit status: 0 on success; 3 when INPUT_BAG is truncated mid-file: every epoch before the
break is processed and the outputs are written, flagged ("truncated": true and a "warning"
in the events JSON, a warning on stderr); 1 with a one-line error for an unreadable bag, a
missing topic or bad parameters (no output is written); 2 for bad command-line usage.
"""

from __future__ import annotations

import argparse
import heapq
import pickle
import sys
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import ExitStack, nullcontext
from dataclasses import dataclass, field
from itertools import chain, islice
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..core.config import ConfigError, first_paragraph, resolve
from ..core.engine import FdiConfig, FdiEngine
from ..core.imu_array import EpochSynchronizer, ImuArrayGeometry
from ..core.input_gate import FrameCheck
from ..core.inputs import NameMapper
from ..core.mounting import MountingCheck, MountingGate
from ..core.results import QuietRun, StepResult
from ..io.bags import (
    BagError,
    BagTruncated,
    BagWriter,
    read_messages,
    read_rates_blocks,
    stamp_to_ns,
)
from ..io.jsonio import write_json
from ..io.threads import one_blas_thread
from ..nodes.specs import (
    IMU_ARRAY_PARAMETERS,
    read_elsewhere,
)
from ..outputs.fdi_outputs import STATISTICS_MODES, FdiOutputs, emit_epoch, output_topics
from .common import check_writable, fail, load_params

PROG = "replay"
EXIT_TRUNCATED = 3  # the input bag ended mid-file: results up to the break, flagged
__all__ = ["ReplayResult", "replay"]


@dataclass
class ReplayResult:
    summary: dict[str, Any]
    rates: list[tuple[int, np.ndarray]] = field(default_factory=list)


def fdi_config_from_file(path: str | Path, node_name: str = "fdi_node") -> FdiConfig:
    """The engine settings in a parameter file (the scenario's own parameters ignored)."""
    params = load_params(path, [node_name, "replay"])
    return FdiConfig.from_parameters(params, ignore=read_elsewhere("replay"))


def imu_array_from_file(path: str | Path, node_name: str = "fdi_node"
                        ) -> dict[str, Any] | None:
    """imu_array_adapter's settings in a parameter file (its section, /**, or the FDI's),
    when it names IMUs (`imu_names`): replay then reads the IMUs' topics and interpolates
    them to epochs as the adapter does. None for a bag of imu_array/rates."""
    params = load_params(path, [node_name, "replay", "imu_array_adapter"])
    if not params.get("imu_names"):
        return None
    names = {s.name for s in IMU_ARRAY_PARAMETERS}
    values, _ = resolve(IMU_ARRAY_PARAMETERS, {k: v for k, v in params.items() if k in names})
    return values


def imu_blocks(path: Path, settings: dict[str, Any]) -> Iterator[Block]:
    """The epochs imu_array_adapter would publish for the IMU topics of a bag, in blocks:
    the messages in the bag's order (a recording's arrival order) through the same
    EpochSynchronizer. BagError for a topic the bag does not have."""
    geometry = ImuArrayGeometry.from_parameters(settings["imu_names"],
                                                settings["imu_orientations"],
                                                settings["orientation_format"])
    topics = [str(t).strip("/") for t in settings["imu_topics"]]
    if len(topics) != len(geometry.imu_names):
        raise ConfigError(f"imu_topics has {len(topics)} topics for "
                          f"{len(geometry.imu_names)} imu_names")
    index = {t: i for i, t in enumerate(topics)}
    sync = EpochSynchronizer(len(topics), settings["epoch_rate_hz"],
                             max_sample_gap=settings["max_sample_gap"],
                             max_latency=settings["max_latency"],
                             start_wait=settings["start_wait"])
    ids = list(geometry.sensor_ids)
    # the adapter's mounting check, as it runs live: the same epochs go to the engine
    gate = MountingGate(MountingCheck(geometry.imu_names, geometry.quaternions,
                                      settings["noise_stddev"]))
    run: list[tuple[int, np.ndarray]] = []
    for topic, _log_ns, msg in read_messages(path, topics):
        w = msg.angular_velocity
        for stamp, r in sync.add(index[topic.strip("/")], stamp_to_ns(msg.header.stamp),
                                 (w.x, w.y, w.z)):
            run += gate.push(stamp, r)
            _tell(gate)
        if len(run) >= READ_AHEAD:
            yield (np.array([t for t, _ in run], dtype=np.int64), ids,
                   np.array([r for _, r in run]))
            run = []
    run += gate.flush()
    _tell(gate)
    if run:
        yield np.array([t for t, _ in run], dtype=np.int64), ids, np.array([r for _, r in run])
    elif not sync.epochs:
        raise BagError(f"the IMU topics {', '.join(topics)} of {path} give no epoch (no "
                       "messages, or stamps that never meet)")


def _tell(gate: MountingGate) -> None:
    """The mounting check's configuration error (ConfigError: replay writes nothing, as
    for a bad parameter; the check decides before the first block goes out)."""
    if gate.verdict is not None and gate.verdict.error:
        raise ConfigError(f"configuration error: {gate.verdict.message}")


Epoch = tuple[int, list[str], np.ndarray]  # stamp (ns), names, velocities
#: consecutive epochs with the same names: stamps (ns), names, velocities (epochs × values)
Block = tuple[np.ndarray, list[str], np.ndarray]

#: Epochs sorted in memory at a time when a bag's stamps go backwards (about 25 MB of six
#: gyros); longer bags are sorted in runs of this many, spilled to temporary files.
SORT_RUN = 65_536
SORT_BLOCK = 128  # epochs per pickled block of a spilled run: what the merge holds per run
#: Epochs after which sensor ids that never appeared stop the FDI: the rest of the bag is
#: then only looked at for them, and the bag refused at its end, or replayed if they came.
EARLY_CHECK = 1000
#: Epochs handed to the engine at a time at most (the bag is read a chunk at a time, and
#: epochs in stamp order are sorted into blocks of this many): about 2 MB.
READ_AHEAD = 4096


class _OutOfOrder(Exception):
    """The stamps of the bag go backwards: it must be replayed sorted."""


class _LateNames(Exception):
    """The sensor ids appeared only after EARLY_CHECK epochs: replay without the early stop."""


def read_blocks(path: Path, topic: str, truncation: list[str],
                frames: FrameCheck | None = None) -> Iterator[Block]:
    """The epochs of the rates topic in the bag's order, streamed in blocks; a bag truncated
    mid-file ends at its break, the reason appended to `truncation`; a warning on stderr for
    each frame_id other than `frames` expects."""
    try:
        for b in read_rates_blocks(path, topic):
            if frames is not None and b.frame_id != frames.expected:
                text = frames.frame(b.frame_id)
                if text:
                    print(f"{PROG}: warning: {text}", file=sys.stderr)
            yield b.stamps_ns, b.names, b.velocities
    except BagTruncated as exc:
        truncation.append(str(exc))


def already_sorted(blocks: Iterable[Block]) -> Iterator[Block]:
    """The blocks as they come, which is their stamp order as long as stamps never go
    backwards (a stable sort leaves such a stream as it is); _OutOfOrder when one does."""
    last = -(2**63)
    for block in blocks:
        s = block[0]
        if s[0] < last or (s[1:] < s[:-1]).any():
            raise _OutOfOrder
        last = int(s[-1])
        yield block


def epochs_of(blocks: Iterable[Block]) -> Iterator[Epoch]:
    """The blocks' epochs one by one."""
    for stamps, names, values in blocks:
        for stamp, row in zip(stamps.tolist(), values, strict=True):
            yield stamp, names, row


def blocks_of(epochs: Iterable[Epoch], block: int) -> Iterator[Block]:
    """Runs of up to `block` consecutive epochs with the same names and number of values."""
    run: list[Epoch] = []
    for epoch in epochs:
        if run and (len(run) == block or epoch[1] != run[0][1] or
                    epoch[2].shape != run[0][2].shape):
            yield _block(run)
            run = []
        run.append(epoch)
    if run:
        yield _block(run)


def _block(run: list[Epoch]) -> Block:
    return (np.array([e[0] for e in run], dtype=np.int64), run[0][1],
            np.array([e[2] for e in run], dtype=np.float64).reshape(len(run), -1))


def sorted_by_stamp(epochs: Iterable[Epoch], run: int = SORT_RUN,
                    block: int = SORT_BLOCK) -> Iterator[Epoch]:
    """The epochs sorted by stamp, stably (equal stamps keep their order), in memory bounded
    by `run` epochs plus `block` per run: an external merge sort through temporary files."""
    numbered = ((e[0], i, e[1], e[2]) for i, e in enumerate(epochs))  # (stamp, i) is unique
    first = sorted(islice(numbered, run))
    if len(first) < run:
        for stamp, _, names, values in first:
            yield stamp, names, values
        return
    with tempfile.TemporaryDirectory(prefix="replay-sort-") as tmp, ExitStack() as files:
        runs = []
        chunk, first = first, []
        while chunk:
            f = files.enter_context(open(Path(tmp) / f"run{len(runs)}", "w+b"))  # noqa: SIM115
            for k in range(0, len(chunk), block):
                pickle.dump(chunk[k : k + block], f, protocol=pickle.HIGHEST_PROTOCOL)
            f.seek(0)
            runs.append(_spilled(f))
            chunk = []  # one run in memory at a time: freed before the next is read
            chunk = sorted(islice(numbered, run))
        for stamp, _, names, values in heapq.merge(*runs):
            yield stamp, names, values


def _spilled(f: BinaryIO) -> Iterator[tuple[int, int, list[str], np.ndarray]]:
    while True:
        try:
            block = pickle.load(f)
        except EOFError:
            return
        yield from block


class EpochCheck:
    """Whether a bag can be the configured array, one epoch at a time: :meth:`verdict`
    refuses (ConfigError) sensor ids that no message carries, or a bag of which no message
    could be used at all (an unknown extra name or a short velocity[] in every one). An FDI
    over such data would claim full redundancy over nothing."""

    def __init__(self, mapper: NameMapper) -> None:
        self.mapper = mapper
        self.missing = set(mapper.sensor_ids)
        self.seen: set[str] = set()
        self.usable = 0
        self.kinds: dict[str, str] = {}
        # one look per distinct set of names (a bag has a handful), then a length check
        self._plans: dict[tuple[str, ...], int] = {}  # names -> their count if usable, else -1

    @property
    def passed(self) -> bool:
        return self.usable > 0 and not self.missing

    def add(self, names: list[str], values: np.ndarray) -> None:
        key = tuple(names)
        size = self._plans.get(key)
        if size is None:
            self.seen.update(key)
            self.missing.difference_update(key)
            m, problem, kind = self.mapper.to_array(key, np.zeros(len(key)))
            size = self._plans[key] = len(key) if m is not None else -1
            if m is None:
                self.kinds.setdefault(kind, problem)
        if size < 0:
            return
        if len(values) == size:
            self.usable += 1
        elif "wrong_length" not in self.kinds:
            self.kinds["wrong_length"] = self.mapper.to_array(key, values)[1]

    def verdict(self) -> None:
        never = [s for s in self.mapper.sensor_ids if s in self.missing]
        if never:
            extra = sorted(self.seen - set(self.mapper.sensor_ids))
            raise ConfigError(
                f"readings do not match sensor_ids: sensor ids never in the bag: "
                f"{', '.join(never)} (the bag's names: "
                f"{', '.join(sorted(self.seen)) or 'none'}"
                + (f"; not in sensor_ids: {', '.join(extra)}" if extra else "") + ")")
        if not self.usable:
            why = "; ".join(f"{problem}" for problem in self.kinds.values())
            raise ConfigError(f"readings do not match sensor_ids: no message of the bag can be "
                              f"used ({why})")


def replay(
    input_bag: Path,
    config: FdiConfig,
    *,
    output: Path | None = None,
    overwrite: bool = False,
    node_name: str = "fdi_node",
    diagnostics_rate: float = 10.0,
    keep_rates: bool = False,
    statistics: str = "diagnostics",
    per_epoch: bool = False,
    imu_array: dict[str, Any] | None = None,
) -> ReplayResult:
    """Process every epoch of `input_bag` in stamp order; optionally write fdi_node's topics
    (`statistics`: when ``fdi/statistics`` is written, one of ``STATISTICS_MODES``). With
    `imu_array` (imu_array_adapter's settings, `imu_array_from_file`), the epochs are those
    the adapter makes of the bag's IMU topics.

    The bag is streamed: memory does not grow with its length. A bag whose stamps never go
    backwards (the usual one) is read once; one whose stamps do is read again and sorted in
    bounded memory (:func:`sorted_by_stamp`). Nothing is written unless the whole replay
    succeeds (the output bag appears only once complete).
    """
    ordered, early = True, True
    # (a re-read warns no more)
    frames = FrameCheck(config.inputs.input_frame_id or config.frame_id)
    while True:
        truncation: list[str] = []
        blocks = read_blocks(input_bag, config.inputs.rates_topic, truncation, frames) \
            if imu_array is None \
            else imu_blocks(input_bag, imu_array)
        try:
            source = already_sorted(blocks) if ordered else \
                blocks_of(sorted_by_stamp(epochs_of(blocks)), READ_AHEAD)
            result = _replay_once(
                source, input_bag, config, early, output=output,
                overwrite=overwrite, node_name=node_name, diagnostics_rate=diagnostics_rate,
                keep_rates=keep_rates, statistics=statistics, per_epoch=per_epoch)
        except _OutOfOrder:
            ordered = False
            continue
        except _LateNames:
            early = False
            continue
        if truncation:
            result.summary.update(truncated=True, warning=truncation[0])
        return result


def _replay_once(
    blocks: Iterator[Block], input_bag: Path, config: FdiConfig, early: bool, *,
    output: Path | None, overwrite: bool, node_name: str, diagnostics_rate: float,
    keep_rates: bool, statistics: str, per_epoch: bool,
) -> ReplayResult:
    mapper = NameMapper(config.sensor_ids)
    check = EpochCheck(mapper)
    engine = FdiEngine(config)
    result = ReplayResult(summary={})
    count = 0
    with BagWriter(output, overwrite=overwrite) if output is not None else nullcontext() as bag:
        outputs = None
        if bag is not None:
            for topic, msgtype in output_topics(statistics):
                bag.add_topic(topic, msgtype)
            outputs = FdiOutputs(config, node_name, bag, diagnostics_rate, statistics)
        run = _Processing(engine, outputs, result if keep_rates else None, per_epoch)
        for stamps, names, values in blocks:
            cols = mapper.columns(names) if check.passed else None
            if cols is not None and values.dtype == np.float64 and \
                    values.shape[1:] == cols.shape:  # the whole block, its names mapped once
                count += stamps.shape[0]
                for a in range(0, stamps.shape[0], READ_AHEAD):
                    run.add_many(stamps[a : a + READ_AHEAD], values[a : a + READ_AHEAD], cols)
                continue
            for at, (stamp_ns, row) in enumerate(zip(stamps.tolist(), values, strict=True)):
                if not check.passed:
                    check.add(names, row)
                    if early and count >= EARLY_CHECK and not check.passed:
                        # only look for the missing ids in the rest of the bag
                        rest = chain(((names, v) for v in values[at + 1 :]),
                                     ((n, v) for _, n, vs in blocks for v in vs))
                        for later, v in rest:
                            check.add(later, v)
                            if check.passed:
                                raise _LateNames
                        check.verdict()
                count += 1
                cols = mapper.columns(names)
                if cols is not None and row.shape == cols.shape:
                    run.add(stamp_ns, row, cols)  # the decoder's array, as to_array takes it
                    continue
                m, problem, kind = mapper.to_array(names, row)
                if m is None:
                    run.flush()
                    run.emit(engine.reject(stamp_ns, problem, kind))
                else:
                    run.add(stamp_ns, m, None)
        run.flush()
        if not count:
            raise BagError(f"topic {config.inputs.rates_topic} in {input_bag} has no messages")
        check.verdict()  # before the output bag is committed
    result.summary = engine.summary()
    return result


def _has_events(res: StepResult) -> bool:
    return bool(res.events)


class _Processing:
    """The engine over the epochs replay reads: in blocks (`FdiEngine.step_block`: the
    quiet stretches at once, equal to epoch-by-epoch processing to rounding), or with
    `per_epoch` through `FdiEngine.step_array` one epoch at a time, bit for bit what
    fdi_node computes. With outputs, a block ends where the diagnostics fall due (their
    stamp schedule) or an event happens, so that they report the engine's state of that
    epoch."""

    def __init__(self, engine: FdiEngine, outputs: FdiOutputs | None,
                 rates: ReplayResult | None, per_epoch: bool) -> None:
        self.engine = engine
        self.outputs = outputs
        self.rates = rates
        self.per_epoch = per_epoch
        self.stamps: list[np.ndarray] = []  # blocks of epochs added since the last flush
        self.rows: list[np.ndarray] = []
        self.pending = 0  # epochs in them
        self._columns: np.ndarray | None = None  # where the rows go (None: whole rows)
        #: the outputs want every epoch's statistics (fdi/statistics at every epoch)
        self.statistics = outputs is not None and outputs.statistics_mode == "every_epoch"

    def add(self, stamp_ns: int, values: np.ndarray, columns: np.ndarray | None) -> None:
        """An epoch's readings: `values` at the configuration's `columns` (None: all of
        them, in its order, NaN where missing)."""
        if self.per_epoch:
            if columns is not None:
                m = np.full(self.engine.n, np.nan)
                m[columns] = values
                values = m
            self.emit(self.engine.step_array(stamp_ns, values))
            return
        self.add_many(np.array([stamp_ns], dtype=np.int64), values[None, :], columns)

    def add_many(self, stamps_ns: np.ndarray, values: np.ndarray,
                 columns: np.ndarray | None) -> None:
        """Epochs' readings (epochs × values) at the same `columns`."""
        if self.per_epoch:
            for stamp_ns, row in zip(stamps_ns.tolist(), values, strict=True):
                self.add(stamp_ns, row, columns)
            return
        if columns is not self._columns or self.pending + stamps_ns.shape[0] > READ_AHEAD:
            self.flush()  # (blocks of a few epochs, a bag's odd messages, gather up to it)
            self._columns = columns
        self.stamps.append(stamps_ns)
        self.rows.append(values)
        self.pending += stamps_ns.shape[0]
        if self.pending >= READ_AHEAD:
            self.flush()

    def emit(self, res: StepResult) -> None:
        if self.rates is not None and res.rate is not None:
            self.rates.rates.append((res.stamp_ns, res.rate))
        if self.outputs is not None:
            emit_epoch(self.engine, self.outputs, res)

    def flush(self) -> None:
        """Process the epochs added since the last flush."""
        if not self.stamps:
            return
        S = self.stamps[0] if len(self.stamps) == 1 else np.concatenate(self.stamps)
        rows = self.rows[0] if len(self.rows) == 1 else np.concatenate(self.rows)
        if self._columns is None:
            M = rows
        else:  # the names of a run of messages, mapped once
            M = np.full((S.shape[0], self.engine.n), np.nan)
            M[:, self._columns] = rows
        self.stamps, self.rows, self.pending = [], [], 0
        engine = self.engine
        if self.outputs is None:
            block = engine.step_block(S, M, statistics=False)
            if self.rates is not None:
                self.rates.rates.extend(block.rates())
            return
        outputs = self.outputs
        i = 0
        while i < S.shape[0]:
            j = outputs.schedule.next_due(S, i)
            block = engine.step_block(S[i : j + 1], M[i : j + 1], statistics=self.statistics,
                                      until=_has_events)
            for piece in block.pieces:
                if not isinstance(piece, QuietRun):
                    self.emit(piece)
                    continue
                if self.rates is not None:
                    self.rates.rates.extend(zip(piece.stamps.tolist(), piece.rates,
                                                strict=True) if piece.rates is not None else ())
                due = outputs.publish_quiet(piece)
                if due is not None:  # at the block's last epoch: the engine's state is its
                    outputs.report(piece.last_result(), due, engine.status())
            i += len(block)


def format_summary(summary: dict[str, Any]) -> str:
    lines = [f"{summary['samples']} epochs, sensors {', '.join(summary['sensor_ids'])}"]
    for ev in summary["events"]:
        who = ", ".join(ev["sensors"]) or "-"
        lines.append(f"  {ev['stamp']:.3f} s  sample {ev['sample']:>7}  {ev['kind']:<10} {who}")
    if not summary["events"]:
        lines.append("  no fault detected")
    lines.append(f"excluded: {', '.join(summary['excluded']) or 'none'}; "
                 f"redundancy mode: {summary['mode']}")
    if summary["rejected"]:
        lines.append("rejected epochs: " + ", ".join(f"{k} {v}" for k, v in
                                                     summary["rejected"].items()))
    if summary.get("lost_messages"):
        lines.append(f"messages lost (from the stamps): {summary['lost_messages']}")
    if summary.get("time_restarts"):
        lines.append(f"time base restarted {summary['time_restarts']} time(s): the clock went "
                     "back (the windows restarted there)")
    measured = summary.get("measured_noise_stddev")
    if measured is not None:
        lines.append(f"noise: noise_stddev {summary['noise_stddev']:.3g} rad/s, measured from "
                     f"parity {measured:.3g} rad/s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(
        prog=PROG, description=first_paragraph(__doc__),
        epilog="exit status: " + " ".join(__doc__.split("Exit status:", 1)[1].split()))
    ap.add_argument("input_bag", type=Path, help="rosbag2 folder or .mcap file")
    ap.add_argument("--params-file", required=True, type=Path, help="ROS 2 parameter file")
    ap.add_argument("--output", type=Path, help="write /diagnostics and fdi/imu to this new bag")
    ap.add_argument("--events", type=Path, help="write the events JSON here")
    ap.add_argument("--node-name", default="fdi_node",
                    help="section of the parameter file to read, besides /** (default fdi_node)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    ap.add_argument("--statistics", choices=STATISTICS_MODES, default="diagnostics",
                    help="when to write the test statistics on fdi/statistics: with the "
                    "diagnostics (10 Hz and every event, the default), at every epoch (for "
                    "`plot`; slower) or never")
    ap.add_argument("--per-epoch", action="store_true",
                    help="process the epochs one at a time, as fdi_node does (outputs bit for "
                    "bit the node's; slower): by default quiet stretches are processed in "
                    "blocks, which equals that to rounding")
    ap.add_argument("-q", "--quiet", action="store_true", help="print no summary")
    args = ap.parse_args(argv)
    try:
        config = fdi_config_from_file(args.params_file, args.node_name)
        for w in config.warnings:
            print(f"{PROG}: warning: {w}", file=sys.stderr)
        if args.events:  # before the output bag is written: fail with nothing left behind
            check_writable(args.events, "--events")
        result = replay(args.input_bag, config, output=args.output, overwrite=args.overwrite,
                        node_name=args.node_name, statistics=args.statistics,
                        per_epoch=args.per_epoch,
                        imu_array=imu_array_from_file(args.params_file, args.node_name))
        if args.events:
            write_json(args.events, result.summary)
    except (BagError, ConfigError, OSError) as exc:
        fail(PROG, str(exc))
    if not args.quiet:
        print(format_summary(result.summary))
    if result.summary.get("noise_warning"):
        print(f"{PROG}: warning: {result.summary['noise_warning']}", file=sys.stderr)
    if result.summary.get("truncated"):
        print(f"{PROG}: warning: {result.summary['warning']}; exit status {EXIT_TRUNCATED}",
              file=sys.stderr)
        return EXIT_TRUNCATED
    return 0


if __name__ == "__main__":
    sys.exit(main())
