"""Small builders shared by the tests (no fixtures: plain functions)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from skewed_imu_fdi.core.engine import FdiConfig, FdiEngine
from skewed_imu_fdi.core.geometry import Geometry, cone5, dodecahedron6
from skewed_imu_fdi.core.results import StepResult
from skewed_imu_fdi.sim.sensor_model import Fault, Motion, SensorErrors, Simulation, simulate

SIGMA = 6.871368e-08  # the paper's noise, rad/s
T0_NS = 1_700_000_000_000_000_000


def geometry_params(name: str) -> dict[str, Any]:
    ids, H = {"dodecahedron6": dodecahedron6, "cone5": cone5}[name]()
    return {"sensor_ids": ids, "sensor_axes": [float(x) for x in H.ravel()]}


def config(name: str = "dodecahedron6", **kw: Any) -> FdiConfig:
    return FdiConfig.from_parameters({**geometry_params(name), "noise_stddev": SIGMA, **kw})


def run_sim(
    geometry: Geometry,
    faults: Sequence[Fault] = (),
    *,
    seed: int,
    duration: float = 3.0,
    rate_hz: float = 200.0,
    motion: Motion | None = None,
    sigma: float = SIGMA,
) -> Simulation:
    return simulate(
        geometry,
        rate_hz=rate_hz,
        duration=duration,
        noise_stddev=sigma,
        errors=SensorErrors.none(geometry.n),
        motion=motion or Motion("sinusoid", amplitude=(0.5, 0.3, 0.2), frequency=(0.4, 0.3, 0.2)),
        faults=faults,
        rng=np.random.default_rng(seed),
    )


def feed(engine: FdiEngine, sim: Simulation, rate_hz: float = 200.0) -> list[StepResult]:
    out = []
    for j in range(sim.t.size):
        out.append(engine.step_array(T0_NS + int(round(sim.t[j] * 1e9)), sim.readings[j]))
    return out


def events_of(results: Sequence[StepResult]) -> list[tuple[float, str, tuple[str, ...]]]:
    """(time since the first epoch in s, kind, sensors) of every event."""
    return [((e.stamp_ns - T0_NS) / 1e9, e.kind, e.sensors) for r in results for e in r.events]
