"""Scenarios of k ordinary 3-axis IMUs, each at its own rate, with stamp jitter and lost
samples (README, 'Arrays of ordinary IMUs'): what their drivers publish as sensor_msgs/Imu.

The array is simulated once at the scenario's `rate_hz` (every IMU's rate must divide it),
its 3k channels being the IMUs' axes (`sensor_ids` NAME/x, NAME/y, NAME/z and `sensor_axes`
as `imu_array_adapter --write-params` writes them); IMU i then takes every rate_hz /
imu_rates[i]-th sample of its three channels, stamped at its true time plus a Gaussian error
of its `imu_stamp_jitter`, and loses each with probability its `imu_dropout` (one value for
every IMU, or one per IMU). Faults are the
scenario's, per channel: a whole IMU fails with one fault per axis.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.config import ConfigError, ParamSpec
from ..core.geometry import Geometry
from ..core.imu_array import ImuArrayGeometry

IMU_SCENARIO_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("imu_names", "string[]", [],
              "an array of 3-axis IMUs instead of single-axis gyros: their names ([] = gyros "
              "on imu_array/rates)"),
    ParamSpec("imu_orientations", "double[]", [],
              "each IMU frame's orientation in the body frame, in orientation_format"),
    ParamSpec("orientation_format", "string", "quaternion_xyzw",
              "how imu_orientations is written: quaternion_xyzw, quaternion_wxyz or rpy",
              choices=("quaternion_xyzw", "quaternion_wxyz", "rpy")),
    ParamSpec("imu_topics", "string[]", [],
              "each IMU's sensor_msgs/Imu topic ([] = imu/NAME/data)"),
    ParamSpec("imu_rates", "double[]", [],
              "each IMU's sample rate, Hz; each must divide rate_hz ([] = rate_hz)"),
    ParamSpec("imu_stamp_jitter", "double[]", [],
              "1-sigma error of an IMU sample's stamp, s, at most 0.01: one value for every "
              "IMU, or one per IMU ([] = 0)"),
    ParamSpec("imu_dropout", "double[]", [],
              "probability that an IMU sample is lost, at most 0.5: one value for every IMU, "
              "or one per IMU ([] = 0)"),
)


@dataclass(frozen=True)
class ImuStream:
    """One IMU's samples: stamps (ns, increasing) and its three rates in its own frame."""

    name: str
    topic: str
    stamps_ns: np.ndarray
    rates: np.ndarray  # samples × 3


@dataclass(frozen=True)
class ImuStreams:
    """How a scenario's array of IMUs samples the simulated channels."""

    geometry: ImuArrayGeometry
    topics: tuple[str, ...]
    steps: tuple[int, ...]  # base samples per IMU sample
    jitter: tuple[float, ...]  # per IMU, s
    dropout: tuple[float, ...]  # per IMU

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any], geometry: Geometry,
                        rate_hz: float) -> ImuStreams | None:
        """From a scenario's resolved values; None without imu_names. ConfigError when the
        scenario's sensors are not the IMUs' channels, or a rate does not divide rate_hz."""
        names = v["imu_names"]
        if not names:
            return None
        g = ImuArrayGeometry.from_parameters(names, v["imu_orientations"],
                                             v["orientation_format"])
        if tuple(geometry.sensor_ids) != g.sensor_ids or \
                not np.allclose(geometry.H, g.H, atol=1e-6):
            raise ConfigError(
                "sensor_ids and sensor_axes must be the IMUs' channels NAME/x, NAME/y, NAME/z "
                "and axes, in imu_names' order (imu_array_adapter --write-params writes them)")
        k = len(g.imu_names)
        topics = list(v["imu_topics"]) or [f"imu/{n}/data" for n in g.imu_names]
        if len(topics) != k:
            raise ConfigError(f"imu_topics has {len(topics)} topics for {k} imu_names")
        rates = list(v["imu_rates"]) or [rate_hz] * k
        if len(rates) != k:
            raise ConfigError(f"imu_rates has {len(rates)} rates for {k} imu_names")
        steps = []
        for name, r in zip(g.imu_names, rates, strict=True):
            step = rate_hz / r if r > 0 else 0.0
            if r <= 0 or abs(step - round(step)) > 1e-9 or round(step) < 1:
                raise ConfigError(f"imu_rates: {r:g} Hz for {name} does not divide rate_hz "
                                  f"{rate_hz:g} (the simulation's rate: a common multiple of "
                                  "the IMUs' rates)")
            steps.append(int(round(step)))
        return cls(g, tuple(topics), tuple(steps),
                   _per_imu(v["imu_stamp_jitter"], "imu_stamp_jitter", g.imu_names, 0.01),
                   _per_imu(v["imu_dropout"], "imu_dropout", g.imu_names, 0.5))

    def streams(self, readings: np.ndarray, stamps_ns: np.ndarray,
                rng: np.random.Generator) -> list[ImuStream]:
        """Each IMU's samples of a simulated run (`readings` at the base rate, channels in
        sensor_ids' order; `stamps_ns` its true sample times)."""
        out = []
        for i, (name, topic, step) in enumerate(zip(self.geometry.imu_names, self.topics,
                                                    self.steps, strict=True)):
            take = np.arange(i % step, stamps_ns.size, step)  # not all on the same sample
            keep = rng.random(take.size) >= self.dropout[i]
            take = take[keep]
            stamps = stamps_ns[take] + np.round(
                rng.normal(0.0, self.jitter[i], take.size) * 1e9).astype(np.int64)
            order = np.argsort(stamps, kind="stable")  # jitter larger than a period
            out.append(ImuStream(name, topic, stamps[order],
                                 readings[take][order][:, 3 * i: 3 * i + 3]))
        return out


def _per_imu(values: Any, name: str, imus: tuple[str, ...], most: float
             ) -> tuple[float, ...]:
    """One value per IMU from [] (0), one value (every IMU's) or one per IMU."""
    vals = [float(x) for x in values] or [0.0]
    if len(vals) == 1:
        vals *= len(imus)
    if len(vals) != len(imus):
        raise ConfigError(f"{name} has {len(vals)} values for {len(imus)} imu_names (one "
                          "for every IMU, or one per IMU)")
    for imu, x in zip(imus, vals, strict=True):
        if not 0.0 <= x <= most:
            raise ConfigError(f"{name}: {x:g} for {imu} is outside [0, {most:g}]")
    return tuple(vals)


def arrivals(streams: list[ImuStream]) -> list[tuple[int, int, int]]:
    """(stamp, IMU, sample) of every IMU's samples in stamp order: the order the drivers'
    messages arrive in (and a recording holds them)."""
    items = [(int(s), i, j) for i, st in enumerate(streams)
             for j, s in enumerate(st.stamps_ns.tolist())]
    items.sort()
    return items
