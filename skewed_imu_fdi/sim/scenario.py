"""Scenarios: a parameter file for `simulate` and `simulator_node` (geometry, errors, faults,
motion, rate, duration, seed) turned into the core's sensor model.

Faults are parallel arrays, the ROS parameter way: ``fault_sensors``, ``fault_kinds``,
``fault_starts`` (s after the first sample), ``fault_magnitudes`` and, optionally,
``fault_ends`` (s; 0 or negative: never ends) and ``fault_duties`` (intermittent faults).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import SHARED_PARAMETERS, ConfigError, ParamSpec, resolve
from ..core.geometry import Geometry, GeometryError
from .imu_streams import IMU_SCENARIO_PARAMETERS, ImuStream, ImuStreams
from .sensor_model import FAULT_KINDS, Fault, Motion, SensorErrors, Simulation, simulate

SCENARIO_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("rate_hz", "double", 200.0, "sample rate, Hz", minimum=0.1, maximum=100000.0,
              why=("0.1 Hz to 100 kHz: the rates a gyro samples at")),
    ParamSpec("duration", "double", 10.0, "length of the run, s", minimum=0.0,
              exclusive_minimum=True,
              why=("positive; a run of more than 2e7 epochs is refused")),
    ParamSpec("seed", "integer", 0, "seed of the errors, noise and faults", minimum=0,
              why=("numpy's seeds are not negative")),
    ParamSpec("start_time", "double", 1700000000.0, "stamp of the first sample, s since the epoch",
              minimum=0.0, exclusive_minimum=True,
              why=("a stamp after the epoch (1970)")),
    ParamSpec("motion", "string", "static",
              "body motion: 'static' (Earth rate), 'sinusoid' or 'recording' (a real IMU bag)",
              choices=("static", "sinusoid", "recording")),
    ParamSpec("latitude_deg", "double", 45.0, "latitude for the Earth rate, deg",
              minimum=-90.0, maximum=90.0,
              why=("a latitude")),
    ParamSpec("motion_amplitude", "double[]", [0.0, 0.0, 0.0],
              "sinusoid amplitude per axis, rad/s"),
    ParamSpec("motion_frequency", "double[]", [0.0, 0.0, 0.0], "sinusoid frequency per axis, Hz"),
    ParamSpec("motion_phase", "double[]", [0.0, 0.0, 0.0], "sinusoid phase per axis, rad"),
    ParamSpec("motion_bag", "string", "",
              "bag with a sensor_msgs/Imu topic whose angular velocity is the motion "
              "(relative paths: to the parameter file)"),
    ParamSpec("motion_bag_topic", "string", "", "Imu topic in motion_bag ('' = the only one)"),
    ParamSpec("motion_start", "double", 0.0,
              "the array sits still (Earth rate only) for this long, s, before the motion "
              "begins (a robot still at power-up)", minimum=0.0,
              why=("not before the first sample")),
    ParamSpec("motion_axis_starts", "double[]", [0.0, 0.0, 0.0],
              "sinusoid: when each axis starts turning, s after motion_start (a robot that "
              "turns about one axis first)"),
    ParamSpec("true_errors_seed", "integer", -1,
              "seed of the drawn sensor errors (-1 = seed)", minimum=-1,
              why=("-1 = the scenario's seed")),
    ParamSpec("fault_sensors", "string[]", [], "faulty sensor ids"),
    ParamSpec("fault_kinds", "string[]", [], f"fault kinds: {', '.join(FAULT_KINDS)}"),
    ParamSpec("fault_starts", "double[]", [], "fault start, s after the first sample"),
    ParamSpec("fault_magnitudes", "double[]", [],
              "bias rad/s, ramp rad/s², noise std rad/s, spike rad/s, scale factor"),
    ParamSpec("fault_ends", "double[]", [], "fault end, s after the first sample (<= 0: never)"),
    ParamSpec("fault_duties", "double[]", [], "spike probability per sample (intermittent)"),
) + IMU_SCENARIO_PARAMETERS


#: the longest run generated at once (a scenario is simulated whole, vectorised)
MAX_EPOCHS = 2e7


@dataclass(frozen=True)
class Scenario:
    """Everything needed to generate one run."""

    geometry: Geometry
    noise_stddev: float
    misalignment_stddev: float
    scale_factor_stddev: float
    bias_stddev: float
    bias_random_walk: float
    frame_id: str
    rate_hz: float
    duration: float
    seed: int
    start_time: float
    motion: Motion
    faults: tuple[Fault, ...]
    errors_seed: int
    #: an array of 3-axis IMUs, each at its own rate (None: gyros on imu_array/rates)
    imus: ImuStreams | None = None

    @classmethod
    def from_parameters(
        cls, params: Mapping[str, Any], base_dir: Path | None = None, *,
        ignore: tuple[str, ...] = (),
    ) -> tuple[Scenario, list[str]]:
        """Validate a scenario's parameters; returns it and the warnings (an unknown name
        is one, unless `ignore`d: the names other readers of the same file take)."""
        v, warnings = resolve(SHARED_PARAMETERS + SCENARIO_PARAMETERS, params, ignore=ignore)
        try:
            geometry = Geometry.from_parameters(v["sensor_ids"], v["sensor_axes"])
        except GeometryError as exc:
            raise ConfigError(f"bad geometry: {exc}") from None
        epochs = v["duration"] * v["rate_hz"]
        if epochs > MAX_EPOCHS:
            raise ConfigError(
                f"duration {v['duration']:g} s at rate_hz {v['rate_hz']:g} is {epochs:.3g} "
                f"epochs, more than {MAX_EPOCHS:.0e} (about {MAX_EPOCHS * 24 * 8 / 1e9:.0f} GB "
                "to generate at once): split the run")
        faults = _faults(v, geometry)
        motion = _motion(v, base_dir)
        imus = ImuStreams.from_parameters(v, geometry, v["rate_hz"])
        return (
            cls(
                geometry=geometry,
                noise_stddev=v["noise_stddev"],
                misalignment_stddev=v["misalignment_stddev"],
                scale_factor_stddev=v["scale_factor_stddev"],
                bias_stddev=v["bias_stddev"],
                bias_random_walk=v["bias_random_walk"],
                frame_id=v["frame_id"],
                rate_hz=v["rate_hz"],
                duration=v["duration"],
                seed=v["seed"],
                start_time=v["start_time"],
                motion=motion,
                faults=faults,
                errors_seed=v["seed"] if v["true_errors_seed"] < 0 else v["true_errors_seed"],
                imus=imus,
            ),
            warnings + list(geometry.warnings),
        )

    def draw_errors(self) -> SensorErrors:
        rng = np.random.default_rng([self.errors_seed, 1])
        return SensorErrors.draw(
            self.geometry.n, rng, self.misalignment_stddev, self.scale_factor_stddev,
            self.bias_stddev,
        )

    def run(self) -> Simulation:
        """Generate the whole run (vectorised, seeded)."""
        return simulate(
            self.geometry,
            rate_hz=self.rate_hz,
            duration=self.duration,
            noise_stddev=self.noise_stddev,
            errors=self.draw_errors(),
            motion=self.motion,
            faults=self.faults,
            rng=np.random.default_rng([self.seed, 2]),
            bias_random_walk=self.bias_random_walk,
        )

    def imu_streams(self, sim: Simulation) -> list[ImuStream]:
        """Each IMU's samples of the run (an IMU scenario's), seeded."""
        assert self.imus is not None, "not a scenario of IMUs"
        return self.imus.streams(sim.readings, self.stamps_ns(sim.t),
                                 np.random.default_rng([self.seed, 3]))

    def stamps_ns(self, t: np.ndarray) -> np.ndarray:
        return int(round(self.start_time * 1e9)) + np.round(t * 1e9).astype(np.int64)


def _faults(v: Mapping[str, Any], geometry: Geometry) -> tuple[Fault, ...]:
    sensors = v["fault_sensors"]
    n = len(sensors)
    for name in ("fault_kinds", "fault_starts", "fault_magnitudes"):
        if len(v[name]) != n:
            raise ConfigError(
                f"parameter '{name}' has {len(v[name])} entries, fault_sensors has {n}"
            )
    for name in ("fault_ends", "fault_duties"):
        if v[name] and len(v[name]) != n:
            raise ConfigError(
                f"parameter '{name}' has {len(v[name])} entries, fault_sensors has {n}"
            )
    out = []
    for i, sid in enumerate(sensors):
        if sid not in geometry.sensor_ids:
            raise ConfigError(f"fault on '{sid}', which is not in sensor_ids")
        kind = v["fault_kinds"][i]
        if kind not in FAULT_KINDS:
            raise ConfigError(
                f"fault kind '{kind}' unknown, expected one of {', '.join(FAULT_KINDS)}"
            )
        end = v["fault_ends"][i] if v["fault_ends"] else 0.0
        duty = v["fault_duties"][i] if v["fault_duties"] else 0.1
        if not 0.0 < duty <= 1.0:
            raise ConfigError(f"fault_duties[{i}] is {duty}, must be in (0, 1]")
        out.append(
            Fault(sid, kind, v["fault_starts"][i], v["fault_magnitudes"][i],
                  end if end > 0 else None, duty)
        )
    return tuple(out)


def _motion(v: Mapping[str, Any], base_dir: Path | None) -> Motion:
    for name in ("motion_amplitude", "motion_frequency", "motion_phase", "motion_axis_starts"):
        if len(v[name]) != 3:
            raise ConfigError(f"parameter '{name}' needs 3 values (x, y, z), got {len(v[name])}")
    recording = None
    if v["motion"] == "recording":
        if not v["motion_bag"]:
            raise ConfigError("motion 'recording' needs parameter 'motion_bag'")
        from ..io.bags import BagError, read_imu_angular_velocity

        path = Path(v["motion_bag"]).expanduser()
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        try:
            recording = read_imu_angular_velocity(path, v["motion_bag_topic"] or None)
        except BagError as exc:
            raise ConfigError(f"motion_bag: {exc}") from None
    return Motion(
        kind=v["motion"],
        latitude_deg=v["latitude_deg"],
        amplitude=tuple(v["motion_amplitude"]),
        frequency=tuple(v["motion_frequency"]),
        phase=tuple(v["motion_phase"]),
        recording=recording,
        start=v["motion_start"],
        axis_starts=tuple(v["motion_axis_starts"]),
    )
