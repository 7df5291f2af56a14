"""What the Monte Carlo harnesses (evaluate, campaign, field) share: the arrays they run on,
their seeds, the engine's parameters and stamps, runs that reuse one engine's state up to a
fault for every fault tried, and the process pool with its progress bar."""

from __future__ import annotations

import functools
import pickle
import sys
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

import numpy as np

from ..core.engine import FdiConfig, FdiEngine, StepResult
from ..core.geometry import Geometry, cone5, dodecahedron6

SEED = 20240606  # the campaign's root seed
T0_NS = 1_700_000_000_000_000_000  # the stamp of a run's first epoch
PAPER_NOISE = 6.871368e-08  # rad/s: the paper's variance 1.55e-11 (deg/s)^2

T = TypeVar("T")
R = TypeVar("R")
#: what an epoch delivers: the readings in configuration order, or by sensor id
Payload = np.ndarray | dict[str, float]


# ----------------------------------------------------------------------- arrays and seeds
def random7() -> tuple[list[str], np.ndarray]:
    """Seven seeded random unit axes (the first draw of SeedSequence([7, 7, 0]))."""
    rng = np.random.default_rng(np.random.SeedSequence([7, 7, 0]))
    H = rng.normal(size=(7, 3))
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    return [f"gyro_{i + 1}" for i in range(7)], H


GEOMETRIES: dict[str, Callable[[], tuple[list[str], np.ndarray]]] = {
    "dodecahedron6": dodecahedron6, "cone5": cone5, "random7": random7,
}


@functools.cache
def build_geometry(name: str) -> Geometry:
    """The geometry of GEOMETRIES[name], built once per process."""
    ids, H = GEOMETRIES[name]()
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


def stamps_of(t: np.ndarray) -> np.ndarray:
    """The stamps (ns) of a simulation's times (s)."""
    return T0_NS + np.round(t * 1e9).astype(np.int64)


def step_stream(engine: FdiEngine, stream: Iterable[tuple[int, int, Payload]]
                ) -> Iterator[tuple[int, StepResult]]:
    """(epoch, result) for each (epoch, stamp, payload) of `stream` through `engine`."""
    for j, stamp, payload in stream:
        if isinstance(payload, dict):
            yield j, engine.step(stamp, payload)
        else:
            yield j, engine.step_array(stamp, payload)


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
                 onset: int) -> None:
        self.config = config
        self.stamps = stamps
        self.readings = readings
        self.onset = onset
        engine = FdiEngine(config)
        healthy = ((j, int(stamps[j]), readings[j]) for j in range(onset))
        #: the events the engine raised before the fault (false alarms)
        self.prefix_events = [e for _, r in step_stream(engine, healthy) for e in r.events]
        #: the compensation filter was still starting up at the onset
        self.calibrating = engine.calibrating
        self._snapshot = EngineSnapshot(engine)

    def engine(self) -> FdiEngine:
        """A fresh copy of the engine at the onset."""
        return self._snapshot.engine()

    def steps(self, stream: Iterable[tuple[int, int, Payload]]
              ) -> Iterator[tuple[int, FdiEngine, StepResult]]:
        """(epoch, engine, result) of `stream` through a fresh copy of the engine."""
        engine = self.engine()
        for j, res in step_stream(engine, stream):
            yield j, engine, res


# --------------------------------------------------------------------------- the pool
def run_pool(fn: Callable[[T], R], items: Sequence[T], jobs: int, *, desc: str, unit: str,
             progress: bool = True, weights: Sequence[int] | None = None,
             smoothing: float = 0.3) -> list[R]:
    """fn of every item on `jobs` processes (in this one for 1), results in item order. The
    progress bar (stderr) counts an item's weight (default 1) when it is done."""
    from tqdm import tqdm

    w = [1] * len(items) if weights is None else list(weights)
    bar = tqdm(total=sum(w), desc=desc, unit=unit, disable=not progress, file=sys.stderr,
               smoothing=smoothing)
    out: list[Any] = [None] * len(items)
    try:
        if jobs <= 1:
            for i, item in enumerate(items):
                out[i] = fn(item)
                bar.update(w[i])
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
                for fut in as_completed(futures):
                    i = futures[fut]
                    out[i] = fut.result()
                    bar.update(w[i])
    finally:
        bar.close()
    return out
