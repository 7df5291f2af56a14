"""The fault campaign's plan (`campaign`): its conditions, fault kinds and multiples, the
engine configuration of each condition, and the cases and sequences it runs."""

from __future__ import annotations

from dataclasses import dataclass

from ..cli.common import ConfigError
from ..core.engine import FdiConfig
from ..core.geometry import Geometry
from ..sim.sensor_model import Motion
from . import field as field_conditions
from .montecarlo import (
    GEOMETRIES,
    PAPER_NOISE,
    build_geometry,
    engine_parameters,
    engine_settings,
)

RATE_HZ = 200.0
ERRORS = {"noise_stddev": 1e-5, "misalignment_stddev": 3.1416e-3, "scale_factor_stddev": 1e-3,
          "bias_stddev": 3e-5}
MULTIPLES = (1.0, 1.5, 3.0, 10.0, 100.0, 1000.0)
GLITCH_MULTIPLES = (10.0, 1000.0)
DOUBLE_MULTIPLES = (1.5, 3.0, 10.0)
#: faults at or above this multiple of their MDF must be detected and isolated
MUST_DETECT = 1.5
AFTER = 4.0  # s of run after the fault start
DROPOUT_S = 0.05
LATE_SHARE = 0.02
SEQUENCE_SPACING = 2.5  # s between the faults of a sequence
SEQUENCE_MULTIPLE = 3.0
PARITY_BOUND = 1.0  # s: a bias of 3 x the isolation limit is isolated within this
MIN_SHARE = 0.05  # a sequence's next parity fault goes on a sensor the rest can isolate
SCHEMA_VERSION = 2
FIELD_SEEDS = (0, 1)  # realisations of every field case in the full campaign


# ------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class Condition:
    """Sensor grade, errors and motion of one column of the campaign."""

    name: str
    noise: float
    errors: bool
    motion: Motion
    fault_start: float

    def describe(self) -> str:
        m = self.motion
        motion = "static" if m.kind == "static" else \
            f"sinusoid {tuple(m.amplitude)} rad/s at {tuple(m.frequency)} Hz"
        errs = ", ".join(f"{k} {v:g}" for k, v in ERRORS.items() if k != "noise_stddev")
        return (f"noise {self.noise:g} rad/s, " + (f"{errs}, compensation on, " if self.errors
                                                   else "no sensor errors, ")
                + f"{motion}, faults at {self.fault_start:g} s")


CONDITIONS: dict[str, Condition] = {
    "errors": Condition("errors", ERRORS["noise_stddev"], True,
                        Motion("sinusoid", amplitude=(2.0, 1.0, 0.5),
                               frequency=(0.3, 0.5, 0.7), phase=(0.0, 1.0, 2.0)), 8.0),
    "clean": Condition("clean", PAPER_NOISE, False,
                       Motion("sinusoid", amplitude=(0.5, 0.3, 0.2),
                              frequency=(0.4, 0.3, 0.2)), 2.0),
    "static": Condition("static", PAPER_NOISE, False, Motion("static"), 2.0),
}


@dataclass(frozen=True)
class Kind:
    """A fault type: how its size is given and what the engine must do about it."""

    name: str
    multiples: tuple[float, ...] | None  # None: sizeless
    expect: str  # 'isolate' or 'ignore' (nothing may be excluded)
    unit: str = ""
    may_detect: bool = False  # for 'ignore' kinds: a detection is fine (a glitch is seen)


KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("bias", MULTIPLES, "isolate", "rad/s"),
    Kind("ramp", MULTIPLES, "isolate", "rad/s^2"),
    Kind("stuck", None, "isolate"),
    Kind("noise", MULTIPLES, "isolate", "rad/s"),
    Kind("scale", MULTIPLES, "isolate", "1"),
    Kind("intermittent", MULTIPLES, "isolate", "rad/s"),
    Kind("nan", None, "isolate"),
    Kind("inf", None, "isolate"),
    Kind("missing", None, "isolate"),
    Kind("dropout", None, "ignore"),
    Kind("glitch", GLITCH_MULTIPLES, "ignore", "rad/s", may_detect=True),
    Kind("late", None, "ignore"),
    Kind("double", DOUBLE_MULTIPLES, "pair", "rad/s"),
    Kind("double_opposed", DOUBLE_MULTIPLES, "pair", "rad/s"),
)}
#: the partner's size over the first sensor's, per double kind
DOUBLE_RATIOS = {"double": 0.8, "double_opposed": -0.6}


def applicable(kind: str, condition: str, n: int = 6) -> bool:
    """Stuck-at on a static array is physically invisible (see the module docstring);
    double faults only where the redundancy mode isolates pairs (n >= 6)."""
    if kind in DOUBLE_RATIOS:
        return n >= 6
    return not (kind == "stuck" and condition == "static")


def engine_config(geometry: Geometry, condition: Condition,
                  detector: str = "mvt") -> FdiConfig:
    params = {**engine_parameters(geometry, condition.noise), **engine_settings(detector)}
    if condition.errors:
        params.update({k: v for k, v in ERRORS.items() if k != "noise_stddev"})
    return FdiConfig.from_parameters(params)


# --------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class Task:
    """One realisation (geometry, condition, sensor): its cases share the run to the fault."""

    geometry: str
    condition: str
    sensor: int
    cases: tuple[tuple[str, float | None], ...]
    detector: str = "mvt"


@dataclass(frozen=True)
class SequenceTask:
    geometry: str
    condition: str
    first: int  # the order starts from this sensor
    detector: str = "mvt"


def plan(quick: bool = False, detector: str = "mvt") -> tuple[list[Task], list[SequenceTask]]:
    """Every case (or the --quick subset: sizes 1.5 x and 1000 x only, glitches of 1000 x,
    one sequence per geometry and condition), for the engine's `detector`."""
    tasks: list[Task] = []
    seqs: list[SequenceTask] = []
    for cname in CONDITIONS:
        for gname in GEOMETRIES:
            geom = build_geometry(gname)
            for j in range(geom.n):
                cases: list[tuple[str, float | None]] = []
                for kind in KINDS.values():
                    if not applicable(kind.name, cname, geom.n):
                        continue
                    if kind.multiples is None:
                        cases.append((kind.name, None))
                        continue
                    mults = kind.multiples
                    if quick:
                        mults = tuple(m for m in mults if m in (MUST_DETECT, 1000.0))
                    cases += [(kind.name, m) for m in mults]
                tasks.append(Task(gname, cname, j, tuple(cases), detector))
            firsts = [0] if quick else list(range(geom.n))
            seqs += [SequenceTask(gname, cname, f, detector) for f in firsts]
    return tasks, seqs


def refusals(detector: str = "mvt", quick: bool = False) -> dict[str, str]:
    """Where the engine refuses the configuration `detector` (its ConfigError), keyed
    'geometry, condition' for the cases and sequences and 'field: geometry, errors, motion'
    for the field: parity_dimensions, for one, is refused without error priors (the clean
    and static conditions), since every direction is then as robust as any other. Those
    are not run, and the report says so."""
    out: dict[str, str] = {}
    for cname, cond in CONDITIONS.items():
        for gname in GEOMETRIES:
            try:
                engine_config(build_geometry(gname), cond, detector)
            except ConfigError as exc:
                out[f"{gname}, {cname}"] = str(exc)
    for gname, errors, mname in field_conditions.field_tasks(quick):
        try:
            field_conditions.field_config(build_geometry(gname), errors,
                                          field_conditions.field_motion(mname), detector)
        except ConfigError as exc:
            out[f"field: {gname}, {errors}, {mname}"] = str(exc)
    return out


