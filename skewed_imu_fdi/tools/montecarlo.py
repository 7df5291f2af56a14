"""What the Monte Carlo harnesses (evaluate, campaign, field) share: the arrays they run on,
their seeds, the engine's parameters and stamps, runs that reuse one engine's state up to a
fault for every fault tried, and the pool with its progress bar: local processes, or the
workers of a Dask distributed cluster (`run_pool`'s `scheduler`)."""

from __future__ import annotations

import contextlib
import functools
import math
import pickle
import re
import sys
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from itertools import islice
from typing import Any, TypeVar

import numpy as np

from ..cli.common import fail
from ..core.config import ConfigError
from ..core.engine import FdiConfig, FdiEngine
from ..core.geometry import Geometry, cone5, dodecahedron6
from ..core.results import StepResult
from ..io.threads import one_blas_thread

SEED = 20240606  # the campaign's root seed
T0_NS = 1_700_000_000_000_000_000  # the stamp of a run's first epoch
PAPER_NOISE = 6.871368e-08  # rad/s: the paper's variance 1.55e-11 (deg/s)^2

T = TypeVar("T")
R = TypeVar("R")
#: what an epoch delivers: the readings in configuration order, or by sensor id
Payload = np.ndarray | dict[str, float]


# ----------------------------------------------------------------------- arrays and seeds
def random_array(n: int) -> tuple[list[str], np.ndarray]:
    """n seeded random unit axes (the first draw of SeedSequence([n, n, 0]))."""
    rng = np.random.default_rng(np.random.SeedSequence([n, n, 0]))
    H = rng.normal(size=(n, 3))
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    return [f"gyro_{i + 1}" for i in range(n)], H


def random7() -> tuple[list[str], np.ndarray]:
    """Seven seeded random unit axes (`random_array`)."""
    return random_array(7)


#: the campaign's arrays
GEOMETRIES: dict[str, Callable[[], tuple[list[str], np.ndarray]]] = {
    "dodecahedron6": dodecahedron6, "cone5": cone5, "random7": random7,
}
#: every array a harness can name (evaluate's (g) adds random arrays of 8–10 gyros)
ARRAYS: dict[str, Callable[[], tuple[list[str], np.ndarray]]] = {
    **GEOMETRIES, **{f"random{n}": functools.partial(random_array, n) for n in (8, 9, 10)},
}


@functools.cache
def build_geometry(name: str) -> Geometry:
    """The geometry of ARRAYS[name], built once per process."""
    ids, H = ARRAYS[name]()
    return Geometry.from_parameters(ids, H.ravel())


def seed_sequence(*parts: object) -> np.random.SeedSequence:
    """A SeedSequence from case parameters (stable across runs and machines)."""
    words = [zlib.crc32(str(p).encode()) for p in parts]
    return np.random.SeedSequence([SEED, *words])


def run_seed(seed: int, key: str, stream: int, item: int, run: int) -> np.random.SeedSequence:
    """The seed of one evaluate run: (seed, experiment, stream, sensor or case, run index)."""
    return np.random.SeedSequence([seed, ord(key), stream, item, run])


# --------------------------------------------------------------------------- the engine
def engine_parameters(geometry: Geometry, noise: float) -> dict[str, Any]:
    """The parameters every harness gives the engine: the array and its noise."""
    return {"sensor_ids": list(geometry.sensor_ids), "sensor_axes": geometry.flat_axes(),
            "noise_stddev": noise}


def engine_settings(spec: str) -> dict[str, Any]:
    """The engine parameters of a campaign's `detector` string: a detector, then optional
    ``;NAME=VALUE`` overrides (``mvt;parity_widening=per_direction``; values parsed as
    YAML, so ``design_rate_stddev=[0.1, 0.1, 1.0]`` is a list), so that a whole
    configuration travels with every task to any worker."""
    import yaml

    name, *rest = spec.split(";")
    out: dict[str, Any] = {"detector": name.strip()}
    for item in rest:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"engine setting '{item}': expected NAME=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    return out


def stamps_of(t: np.ndarray) -> np.ndarray:
    """The stamps (ns) of a simulation's times (s)."""
    return T0_NS + np.round(t * 1e9).astype(np.int64)


#: epochs of a stream taken at a time into `FdiEngine.step_block`
STREAM_BLOCK = 1024


def step_stream(engine: FdiEngine, stream: Iterable[tuple[int, int, Payload]]
                ) -> Iterator[tuple[int, StepResult]]:
    """(epoch, result) for each (epoch, stamp, payload) of `stream` through `engine`: the
    quiet runs at once (`FdiEngine.step_quiet`, without per-epoch statistics: equal to
    epoch-by-epoch processing to rounding), every other epoch by `step_array`. Each result
    comes with the engine in the state that epoch left it in, or, within a quiet run, at
    the run's end, where the states, the decision and the excluded sensors are the same;
    a stream read up to some epoch and dropped has been processed STREAM_BLOCK epochs
    beyond it at most."""
    it = iter(stream)
    while chunk := list(islice(it, STREAM_BLOCK)):
        rows: list[np.ndarray | None] = []
        for _, _, payload in chunk:
            if isinstance(payload, dict):
                try:
                    payload = engine.readings_array(payload)
                except (KeyError, TypeError, ValueError):  # step() says what is wrong
                    payload = None
            elif np.shape(payload) != (engine.n,):
                payload = None  # step_array says what is wrong
            rows.append(payload)
        yield from _in_blocks(engine, chunk, rows)


def stepped_epochs(engine: FdiEngine, stamps: np.ndarray, readings: np.ndarray,
                   first: int = 0) -> Iterator[tuple[int, StepResult]]:
    """(epoch, result) of the epochs of these arrays (stamps int64, readings B × n) that
    `step_array` processes, each with the engine in the state it left; the others are
    processed at once in quiet runs (`FdiEngine.step_quiet`), which raise no event and
    change neither the states, nor the decision, nor the excluded sensors, so whatever
    watches those sees all there is. Epochs count from `first`."""
    at, n = 0, stamps.shape[0]
    while at < n:
        run = engine.step_quiet(stamps[at:], readings[at:], statistics=False)
        if run is not None:
            at += len(run)
        if at < n:
            yield first + at, engine.step_array(int(stamps[at]), readings[at])
            at += 1


def _in_blocks(engine: FdiEngine, chunk: list[tuple[int, int, Payload]],
               rows: list[np.ndarray | None]) -> Iterator[tuple[int, StepResult]]:
    """The epochs of `chunk` (their readings `rows`; None: `step` or `step_array` judges
    the payload) through the engine, quiet runs at once."""
    i, n = 0, len(chunk)
    while i < n:
        if rows[i] is None:
            j, stamp, payload = chunk[i]
            yield j, (engine.step(stamp, payload) if isinstance(payload, dict) else
                      engine.step_array(stamp, payload))
            i += 1
            continue
        end = i
        while end < n and rows[end] is not None:
            end += 1
        stamps = np.array([c[1] for c in chunk[i:end]], dtype=np.int64)
        M = np.array(rows[i:end])
        at = 0
        while at < end - i:
            run = engine.step_quiet(stamps[at:], M[at:], statistics=False)
            if run is not None:
                for res in run.results():
                    yield chunk[i + at][0], res
                    at += 1
            if at < end - i:
                yield chunk[i + at][0], engine.step_array(int(stamps[at]), M[at])
                at += 1
        i = end


# ------------------------------------------------------------------ minimum detectable faults
BISECTION_TOLERANCE = 0.002  # of the physical limit
BRACKET_LIMIT = 256.0  # give up above this many times the physical limit


def critical_size(detects: Callable[[float], bool], scale: float) -> float:
    """Smallest size (to BISECTION_TOLERANCE × scale) at which `detects` holds, by bisection;
    0 when it holds without a fault, inf when not even at BRACKET_LIMIT × scale."""
    if detects(0.0):
        return 0.0
    lo, hi = 0.0, 2.0 * scale
    while not detects(hi):
        lo, hi = hi, 2.0 * hi
        if hi > BRACKET_LIMIT * scale:
            return math.inf
    while hi - lo > BISECTION_TOLERANCE * scale:
        mid = 0.5 * (lo + hi)
        if detects(mid):
            hi = mid
        else:
            lo = mid
    return hi


def quantile_size(sizes: Sequence[float], p: float) -> float:
    """Smallest size at which the fraction of runs with critical size ≤ it reaches p."""
    s = sorted(sizes)
    if not s:
        return math.nan
    return s[max(0, math.ceil(p * len(s) - 1e-9) - 1)]


def finite_or_none(x: float) -> float | None:
    """JSON-friendly: None for inf and NaN (no such size), else a float at 6 digits."""
    return None if not math.isfinite(x) else float(f"{x:.6g}")


class EngineSnapshot:
    """An engine's state, pickled: every `engine()` is a fresh, independent copy of it."""

    def __init__(self, engine: FdiEngine) -> None:
        self._state = pickle.dumps(engine)

    def engine(self) -> FdiEngine:
        return pickle.loads(self._state)


class Run:
    """One realisation through one engine: the engine steps to the fault's onset once, and
    every fault tried continues from a snapshot of it (common random numbers)."""

    def __init__(self, config: FdiConfig, stamps: np.ndarray, readings: np.ndarray,
                 onset: int, *, stop_at_event: bool = False) -> None:
        self.config = config
        self.stamps = stamps
        self.readings = readings
        self.onset = onset
        engine = FdiEngine(config)
        #: the events the engine raised before the fault (false alarms); with
        #: `stop_at_event`, those of the first epoch that raised any, the engine left there
        #: (for a caller that drops such a run)
        self.prefix_events = []
        for _, r in stepped_epochs(engine, stamps[:onset], readings[:onset]):
            self.prefix_events.extend(r.events)
            if stop_at_event and self.prefix_events:
                break
        #: the compensation filter was still starting up at the onset
        self.calibrating = engine.calibrating
        self._snapshot = EngineSnapshot(engine)

    def engine(self) -> FdiEngine:
        """A fresh copy of the engine at the onset."""
        return self._snapshot.engine()

    def change_engine(self, change: Callable[[FdiEngine], None]) -> None:
        """Apply `change` to the engine at the onset, for every copy from now on (a
        threshold set once the start-up is over)."""
        engine = self._snapshot.engine()
        change(engine)
        self._snapshot = EngineSnapshot(engine)

    def stepped(self, readings: np.ndarray, first: int
                ) -> Iterator[tuple[int, FdiEngine, StepResult]]:
        """(epoch, engine, result) of the epochs of `readings` (from epoch `first` on, in
        configuration order) that a fresh copy of the engine processes one by one
        (`stepped_epochs`: the others are quiet)."""
        engine = self.engine()
        stamps = self.stamps[first : first + readings.shape[0]]
        for j, res in stepped_epochs(engine, stamps, readings, first):
            yield j, engine, res

    def steps(self, stream: Iterable[tuple[int, int, Payload]]
              ) -> Iterator[tuple[int, FdiEngine, StepResult]]:
        """(epoch, engine, result) of `stream` through a fresh copy of the engine."""
        engine = self.engine()
        for j, res in step_stream(engine, stream):
            yield j, engine, res


# --------------------------------------------------------------------------- the pool
class SchedulerError(RuntimeError):
    """The Dask scheduler cannot be reached, or its workers cannot run the package."""


def run_pool(fn: Callable[[T], R], items: Sequence[T], jobs: int, *, desc: str, unit: str,
             progress: bool = True, weights: Sequence[int] | None = None,
             smoothing: float = 0.3, scheduler: Any = None) -> list[R]:
    """fn of every item on `jobs` processes (in this one for 1), or on the workers of the
    Dask distributed cluster whose scheduler is `scheduler` (an address such as
    ``tcp://10.0.0.5:8786``, or a ``distributed.Client``); results in item order either
    way, so a seeded item gives the same result wherever it runs. The progress bar (stderr)
    counts an item's weight (default 1) when it is done."""
    from tqdm import tqdm

    w = [1] * len(items) if weights is None else list(weights)
    bar = tqdm(total=sum(w), desc=desc, unit=unit, disable=not progress, file=sys.stderr,
               smoothing=smoothing)
    out: list[Any] = [None] * len(items)
    try:
        if scheduler is not None:
            for i, result in _on_cluster(fn, items, scheduler):
                out[i] = result
                bar.update(w[i])
        elif jobs <= 1:
            for i, item in enumerate(items):
                out[i] = fn(item)
                bar.update(w[i])
        else:
            with ProcessPoolExecutor(max_workers=jobs, initializer=one_blas_thread) as pool:
                futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
                for fut in as_completed(futures):
                    i = futures[fut]
                    out[i] = fut.result()
                    bar.update(w[i])
    finally:
        bar.close()
    return out


#: how long connecting to a Dask scheduler may take
CONNECT_TIMEOUT_S = 15.0


#: a scheduler's address: [protocol://]host:port
_ADDRESS = re.compile(r"^(?:[a-z][a-z0-9+]*://)?(?:\[[0-9a-fA-F:.]+\]|[^\s:/\[\]]+):\d{1,5}$")


def distributed() -> tuple[Any, Any]:
    """Dask distributed's ``Client`` and ``as_completed``: an optional dependency, needed
    by ``--scheduler`` only (SchedulerError, saying how to install it, without it)."""
    try:
        from distributed import Client, as_completed
    except ImportError as err:
        raise SchedulerError(
            f"--scheduler needs Dask's 'distributed' package, which is not installed ({err}): "
            "pip install distributed (or apt install python3-distributed), here and on the "
            "workers") from err
    return Client, as_completed


def connect(scheduler: str) -> Any:
    """A ``distributed.Client`` of the scheduler at `scheduler`, or SchedulerError."""
    if not _ADDRESS.match(scheduler):
        raise SchedulerError(f"--scheduler {scheduler!r} is not an address like "
                             f"tcp://HOST:PORT (dask scheduler prints it as it starts)")
    Client, _ = distributed()
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        detail = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: {detail}") \
            from err


@contextlib.contextmanager
def scheduler_client(prog: str, address: str | None) -> Iterator[Any]:
    """For a harness's main: the Client of the scheduler at `address` (None: no cluster, the
    local pool), closed at the end; a SchedulerError, connecting or while the work runs,
    ends the program in one line."""
    if address is None:
        yield None
        return
    try:
        client = connect(address)
    except SchedulerError as exc:
        fail(prog, str(exc))
    try:
        yield client
    except SchedulerError as exc:
        fail(prog, str(exc))
    finally:
        client.close()


def workers(client: Any) -> int:
    """How many workers the cluster of `client` has now."""
    return len(client.scheduler_info().get("workers", {}))


def _check_workers(client: Any, fn: Callable[..., Any]) -> None:
    """SchedulerError unless every worker can import the module `fn` comes from (a task
    that cannot be unpickled on a worker would otherwise never finish)."""
    module = getattr(getattr(fn, "func", fn), "__module__", None)
    if not module or module == "__main__":
        return

    def importable(name: str) -> bool:  # sent by value: the workers need nothing of ours
        import importlib.util

        try:
            return importlib.util.find_spec(name) is not None
        except ImportError:
            return False

    try:
        client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
    except (TimeoutError, OSError) as err:
        raise SchedulerError(f"no Dask worker joined the scheduler within "
                             f"{CONNECT_TIMEOUT_S:g} s (start one with `dask worker "
                             f"ADDRESS`)") from err
    found = client.run(importable, module)
    missing = sorted(w for w, ok in found.items() if not ok)
    if missing:
        raise SchedulerError(
            f"a Dask worker cannot import {module!r} ({len(missing)} of {len(found)} "
            f"workers, {missing[0]} first): install skewed_imu_fdi and its requirements "
            f"where the workers run")


def _on_one_blas_thread(fn: Callable[[T], R], item: T) -> R:
    """fn(item) in a worker limited to one BLAS thread (`io.threads`)."""
    one_blas_thread()
    return fn(item)


def _on_cluster(fn: Callable[[T], R], items: Sequence[T], scheduler: Any
                ) -> Iterator[tuple[int, R]]:
    """(index, fn(item)) for every item as the cluster's workers finish them."""
    Client, completed = distributed()
    own = not isinstance(scheduler, Client)
    client = connect(scheduler) if own else scheduler
    try:
        _check_workers(client, fn)
        # every item its own task, on one BLAS thread per worker process
        futures = client.map(functools.partial(_on_one_blas_thread, fn), list(items), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in completed(futures, loop=client.loop):
            try:
                result = fut.result()
            except ModuleNotFoundError as err:  # a worker without the package
                raise SchedulerError(
                    f"a Dask worker cannot import {err.name!r}: install skewed_imu_fdi and "
                    f"its requirements where the workers run") from err
            yield index[fut.key], result
    finally:
        if own:
            client.close()
