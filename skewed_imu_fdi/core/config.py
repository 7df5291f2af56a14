"""Parameters: one table of specs shared by the engine, the simulator, the ROS nodes and the
README, and the loading of ROS 2 parameter files (``NODE: ros__parameters:`` or ``/**:``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..topics import RATES_TOPIC


def first_paragraph(doc: str | None) -> str:
    """A module docstring's first paragraph on one line, in plain text (a command's --help
    description: its first line alone would stop mid-sentence)."""
    head = (doc or "").strip().split("\n\n", 1)[0]
    return " ".join(plain_text(head).split())


_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj):`~?\.*([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain_text(doc: str) -> str:
    """A docstring as --help shows it: Sphinx roles (:class:`X`) and literals (``x``)
    written as their plain text."""
    return _LITERAL.sub(r"\1", _ROLE.sub(r"\1", doc))


class ConfigError(ValueError):
    """A parameter file or value that cannot be used; the message names the parameter."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ROS type, default, allowed range or choices, one-line description."""

    name: str
    type: str  # 'string', 'string[]', 'double', 'double[]', 'integer', 'bool'
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = True
    exclusive_minimum: bool = False
    #: why the range is what it is (said in a refusal and in the parameter table)
    why: str = ""


SHARED_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("sensor_ids", "string[]", None, "n sensor ids, matched by name in imu_array/rates"),
    ParamSpec("sensor_axes", "double[]", None,
              "unit input axes in the body frame, row by row (3n values)"),
    ParamSpec("noise_stddev", "double", None, "white-noise standard deviation of one sample, rad/s",
              minimum=1e-12, maximum=1.0,
              why=("below 1e-12 rad/s no gyro samples, and σ² leaves the normal floats; above 1 "
                   "rad/s (57 °/s) per sample a gyro measures no rate")),
    ParamSpec("misalignment_stddev", "double", 0.0, "prior 1-sigma input-axis misalignment, rad",
              minimum=0.0, maximum=0.1,
              why=("beyond 0.1 rad the filter's small-angle model of section 4 does not hold")),
    ParamSpec("scale_factor_stddev", "double", 0.0, "prior 1-sigma scale-factor error",
              minimum=0.0, maximum=0.1,
              why=("beyond 10 % the filter's first-order model of section 4 does not hold")),
    ParamSpec("bias_stddev", "double", 0.0, "prior 1-sigma initial bias, rad/s",
              minimum=0.0, maximum=10.0, why="a bias beyond 10 rad/s is no gyro's"),
    ParamSpec("bias_random_walk", "double", 0.0,
              "bias instability: density of each bias's random walk, rad/s/sqrt(s) "
              "(0 = constant biases)", minimum=0.0, maximum=1.0,
              why=("beyond 1 rad/s/√s a bias is no bias but noise")),
    ParamSpec("frame_id", "string", "imu_array", "body frame of sensor_axes and of fdi/imu"),
    ParamSpec("sensor_groups", "string[]", [],
              "which sensors fail together (the axes of one IMU), one group name per sensor: "
              "a group is one fault hypothesis, and isolating it excludes all its sensors "
              "(default: each sensor its own group)"),
)

FDI_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("detector", "string", "mvt",
              "decision test: 'mvt' (mean value test, isolation by excluded-sensor hypotheses, "
              "eqs. 8-15), 'glt' (generalized likelihood test, max-DFI isolation) or 'glr' "
              "(sequential: window-limited GLR over the change time and the fault size, "
              "isolation by the hypotheses at its change time)",
              choices=("mvt", "glt", "glr")),
    ParamSpec("glr_window", "integer", 400,
              "glr: the longest change-time horizon, epochs (a fault too small to be detected "
              "within it is not detected)", minimum=2, maximum=100000,
              why=("at least 2 epochs to tell a change time; above 1e5 the GLR's sums cost more "
                   "than they find")),
    ParamSpec("glr_arl0", "double", 0.0,
              "glr: mean epochs between false alarms its threshold is set for (ARL0; 0 = "
              "1 / false_alarm_probability)",
              minimum=0.0, maximum=1e15,
              why=("beyond 1e15 epochs (160,000 years at 200 Hz) no false alarm is ever seen: the "
                   "detector only loses sensitivity")),
    ParamSpec("parity_design", "string", "optimal_robust",
              "parity basis: 'optimal_robust' (eqs. 6-7) or 'potter'",
              choices=("optimal_robust", "potter")),
    ParamSpec("parity_dimensions", "integer", 0,
              "optimal_robust: test within only the m most robust parity directions (smallest "
              "eigenvalues of eqs. 6-7) and their subspaces blind to each hypothesis; 0 = all "
              "n - 3. Fewer directions see less of the sensor errors but isolate fewer faults "
              "(the isolability report says which); refused where the m are no more robust "
              "than the rest (needs error priors and design_rate_stddev differing by axis) "
              "or do not see a sensor", minimum=0, maximum=1000,
              why=("0 = all; at most n − 3 are there (above, refused with the geometry's count)")),
    ParamSpec("parity_widening", "string", "auto",
              "how sensor errors widen the tests: 'max_eigenvalue' (every direction by the "
              "largest eigenvalue of the compensation error's parity covariance; without "
              "compensation, none), 'per_direction' (each direction of each hypothesis by "
              "its own error variance: the compensation filter's remaining uncertainty, or "
              "without compensation the error priors at the rate; not with glr) or 'auto' "
              "(per_direction with compensation off and error priors given, else "
              "max_eigenvalue)", choices=("auto", "max_eigenvalue", "per_direction")),
    ParamSpec("design_rate_stddev", "double[]", [],
              "optimal_robust: RMS body rate about x, y, z (rad/s) the robust directions are "
              "designed for (3 values; empty = the same on every axis)", minimum=0.0,
              why=("a standard deviation: not negative")),
    ParamSpec("window", "integer", 50,
              "samples k in the sliding mean of the parity vector, eq. (10)",
              minimum=1, maximum=100000,
              why=("at least one sample; above 1e5 a window lags the fault by minutes")),
    ParamSpec("false_alarm_probability", "double", 1e-8,
              "per-epoch false-alarm probability of the detector (sets the chi-square "
              "thresholds; split between the window and the snapshot test)",
              minimum=1e-15, maximum=0.5,
              why=("1e-15 is the χ² quantiles' reach; above 0.5 every other epoch alarms")),
    ParamSpec("threshold_scale", "double", 1.0,
              "multiplies every chi-square threshold of false_alarm_probability (1 = as "
              "computed): a threshold calibrated by Monte Carlo or on healthy bags where the "
              "sensor errors are not Gaussian noise (evaluate's calibrated claim (c))",
              minimum=0.01, maximum=1e6,
              why=("below 0.01 every epoch alarms; 1e6 makes the smallest fault detected "
                   "about a thousand times the default's, and anything above 2 is said at "
                   "start-up with the MDF it implies")),
    ParamSpec("isolation_probability", "double", 0.0,
              "per-epoch probability of wrongly rejecting the true hypothesis in isolation "
              "(0 = same as false_alarm_probability)", minimum=0.0, maximum=0.5,
              why=("0 = false_alarm_probability; above 0.5 isolation is a coin toss")),
    ParamSpec("isolation_rule", "string", "consistent_sets",
              "how a detected fault is isolated: 'consistent_sets' (exclude only what every "
              "minimal consistent fault set blames, quarantine what any blames; a healthy gyro "
              "is excluded with probability at most isolation_error) or 'paper' (each "
              "detector's own rule: MVT's smallest quiet set, GLT's largest DFI; a baseline "
              "that can blame a healthy gyro under two faults)",
              choices=("consistent_sets", "paper")),
    ParamSpec("isolation_error", "double", 1e-3,
              "consistent_sets: the probability, per detected fault, that an isolation "
              "excludes a healthy gyro (spent over the tests' looks since the detection)",
              minimum=1e-12, maximum=0.5,
              why=("1e-12 is the χ² quantiles' reach; above 0.5 the bound means nothing")),
    ParamSpec("max_simultaneous_faults", "integer", 2,
              "largest fault set the isolation hypotheses consider (1 = single faults)",
              minimum=1, maximum=3,
              why=("the bank holds every set of that many: above 3 it grows past any array's use")),
    ParamSpec("confirm_epochs", "integer", 3,
              "epochs the same unique hypothesis must hold before its sensors are excluded",
              minimum=1, maximum=100000,
              why=("at least one; above 1e5 nothing is ever excluded")),
    ParamSpec("ambiguity_epochs", "integer", 0,
              "epochs a detected fault may stay unresolved before 'ambiguous' is reported "
              "(0 = window)", minimum=0, maximum=1000000,
              why=("0 = window; above 1e6 (83 min at 200 Hz) never said")),
    ParamSpec("clear_epochs", "integer", 0,
              "quiet epochs after which an unisolated detection is cleared (0 = window)",
              minimum=0, maximum=1000000,
              why=("0 = window; above 1e6 (83 min at 200 Hz) a detection never clears")),
    ParamSpec("snapshot_test", "bool", True,
              "also test every epoch on its own (k = 1), so that a large fault is caught at "
              "its first sample; the window and the snapshot test each get half of "
              "false_alarm_probability"),
    ParamSpec("withhold_rate_on_detection", "bool", True,
              "publish no rate while a detected fault is not yet isolated"),
    ParamSpec("compensation", "string", "auto",
              "sensor-error compensation filter (section 4): 'auto' (on when any error prior "
              "is non-zero), 'on' or 'off'", choices=("auto", "on", "off")),
    ParamSpec("rate_process_noise", "double", 10.0,
              "random-walk density of the body rate in the compensation filter, rad/s/sqrt(s) "
              "(eq. (18)); large for a maneuvering robot, ~2e-6 for the paper's static unit",
              minimum=0.0, maximum=1e6,
              why="beyond 1e6 rad/s/√s the filter follows the noise, not a body"),
    ParamSpec("compensation_period", "integer", 10,
              "once calibrated, epochs between updates of the compensation filter (1 = every "
              "epoch); the estimates are converged by then, and slower adaptation is the "
              "bounded adaptation that keeps a slowly growing fault from being learned",
              minimum=1, maximum=10000,
              why=("at least every epoch; above 1e4 the filter stops following drift")),
    ParamSpec("suspicion_probability", "double", 1e-3,
              "per-epoch probability above which an epoch counts as suspicious: the "
              "compensation filter then does not learn from it", minimum=1e-15, maximum=0.5,
              why=("1e-15 is the χ² quantiles' reach; above 0.5 the filter learns from nothing")),
    ParamSpec("glitch_samples", "integer", 3,
              "a burst of up to this many epochs that alarm the snapshot test is a glitch: "
              "it is left out of the window (which lags this many epochs to know), and what "
              "only the snapshot test sees must outlast it before anything is excluded "
              "(0 = off)", minimum=0, maximum=1000,
              why=("0 = off; above 1000 (5 s at 200 Hz) a fault passes as a glitch")),
    ParamSpec("missing_timeout", "double", 0.1,
              "stamp time a sensor may give no finite reading (missing, NaN, inf) before it is "
              "excluded; until then the epochs skip the tests and the rate uses the others",
              minimum=1e-3, maximum=3600.0,
              why=("stamp time: below 1 ms shorter than a sample period; above an hour "
                   "no silence is waited out")),
    ParamSpec("max_gap", "double", 1.0,
              "a jump of the stamps longer than this (s) starts the test window afresh",
              minimum=1e-3, maximum=3600.0,
              why=("stamp time: below 1 ms every sample period is a gap; above an hour "
                   "nothing before a gap is worth keeping")),
    ParamSpec("intermittent_hits", "integer", 5,
              "epochs whose own test names the same sensors, within intermittent_period, "
              "that isolate an intermittent fault (spikes that never fill a window)",
              minimum=2, maximum=100000,
              why=("two at least, or one spike isolates; above 1e5 never")),
    ParamSpec("intermittent_period", "double", 1.0,
              "the period, s, over which intermittent_hits are counted",
              minimum=1e-3, maximum=3600.0,
              why=("below 1 ms no two epochs count together; above an hour spikes a long "
                   "time apart are not one fault")),
    ParamSpec("max_rate", "double", 1000.0,
              "a reading above this (rad/s) is not physical (a corrupted value): that gyro "
              "counts as silent for the epoch, and is excluded if it stays so for "
              "missing_timeout",
              minimum=0.0, exclusive_minimum=True, maximum=1e6,
              why="1e6 rad/s is no rotation"),
    ParamSpec("rates_topic", "string", RATES_TOPIC, "input topic (sensor_msgs/JointState)"),
    ParamSpec("input_frame_id", "string", "",
              "the header.frame_id expected on rates_topic: '' = frame_id (the body frame of "
              "sensor_axes), '*' = any; another frame is used, with one WARN per frame seen "
              "(axes given in one frame, rates in another, read as one)"),
)


def _type_ok(spec: ParamSpec, value: Any) -> Any:
    """Check (and lightly coerce: int → double) a value against its spec; return it."""
    t = spec.type
    name = spec.name
    if t == "string":
        if {"on", "off"} <= set(spec.choices):
            value = _on_off(value)
        if not isinstance(value, str):
            raise ConfigError(f"parameter '{name}' must be a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise ConfigError(
                f"parameter '{name}' is '{value}', expected one of: {', '.join(spec.choices)}"
            )
        return value
    if t == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"parameter '{name}' must be true or false, got {value!r}")
        return value
    if t == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"parameter '{name}' must be an integer, got {value!r}")
        _range_ok(spec, value)
        return value
    if t == "double":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"parameter '{name}' must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"parameter '{name}' must be finite, got {value!r}")
        _range_ok(spec, value)
        return value
    if t in ("string[]", "double[]"):
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ConfigError(f"parameter '{name}' must be a list, got {value!r}")
        if t == "string[]":
            if not all(isinstance(v, str) for v in value):
                raise ConfigError(f"parameter '{name}' must be a list of strings")
            return [str(v) for v in value]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            raise ConfigError(f"parameter '{name}' must be a list of numbers")
        out = [float(v) for v in value]
        bad = [i for i, v in enumerate(out) if not math.isfinite(v)]
        if bad:
            raise ConfigError(f"parameter '{name}' must be finite: {value[bad[0]]!r} at index "
                              f"{bad[0]} is not finite")
        return out
    raise AssertionError(t)


_ON = ("true", "yes", "on")
_OFF = ("false", "no", "off")


def _on_off(value: Any) -> Any:
    """An on/off choice written as YAML writes booleans: YAML 1.1 (rcl's parameter files,
    ``-p``) reads an unquoted on/off, true/false, yes/no as a bool; quoted, any of them."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, str):
        low = value.strip().lower()
        if low in _ON:
            return "on"
        if low in _OFF:
            return "off"
    return value


def _range_ok(spec: ParamSpec, value: float) -> None:
    lo, hi = spec.minimum, spec.maximum
    why = f" ({spec.why})" if spec.why else ""
    if lo is not None and (value < lo or (spec.exclusive_minimum and value <= lo)):
        rel = ">" if spec.exclusive_minimum else ">="
        raise ConfigError(f"parameter '{spec.name}' is {value!r}, must be {rel} {lo:g}{why}")
    if hi is not None and value > hi:
        raise ConfigError(f"parameter '{spec.name}' is {value!r}, must be <= {hi:g}{why}")


def resolve(
    specs: Sequence[ParamSpec], params: Mapping[str, Any], *, ignore: Sequence[str] = ()
) -> tuple[dict[str, Any], list[str]]:
    """Validate `params` against `specs`, fill defaults; return (values, warnings).

    Unknown names give a warning (a typo in a parameter file should not pass silently);
    a missing parameter without a default is an error.
    """
    by_name = {s.name: s for s in specs}
    out: dict[str, Any] = {}
    for spec in specs:
        if spec.name in params and params[spec.name] is not None:
            out[spec.name] = _type_ok(spec, params[spec.name])
        elif spec.default is None:
            raise ConfigError(f"parameter '{spec.name}' is required ({spec.description})")
        else:
            out[spec.name] = spec.default
    warnings = [
        f"unknown parameter '{k}' ignored"
        for k in params
        if k not in by_name and k not in ignore and not k.startswith("qos_overrides")
        and k != "use_sim_time"
    ]
    return out, warnings
