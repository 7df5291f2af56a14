"""What evaluate's experiments and their report (evaluate_report) both need: the settings the
paper leaves out, the methods compared, and the experiments' keys."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

from .montecarlo import PAPER_NOISE

#: the paper's sensor errors (section 5), in SI units
PAPER_ERRORS = {
    "misalignment_stddev": math.radians(0.018),  # 3.1416e-4 rad
    "scale_factor_stddev": 0.001,
    "bias_stddev": math.radians(0.00004),  # 6.9813e-7 rad/s
}
SIGMA = PAPER_NOISE  # the paper's noise: variance 1.55e-11 (deg/s)^2, in rad/s
DEG = 180.0 / math.pi
EXPERIMENTS = ("a", "b", "c", "d", "e", "f", "g")
#: the paper's methods: parity design + decision test (GLT with its own isolation rule, the
#: paper's baseline; MVT with the FDI's, isolation_rule consistent_sets)
METHODS: dict[str, dict[str, str]] = {
    "potter+glt": {"parity_design": "potter", "detector": "glt", "isolation_rule": "paper"},
    "optimal_robust+mvt": {"parity_design": "optimal_robust", "detector": "mvt"},
}
#: experiment (f), sequential detection: the detectors compared, each with its parity design
#: (glr's glr_arl0 left at 0: its threshold follows the false-alarm probability)
SEQUENTIAL_METHODS: dict[str, dict[str, str]] = {
    "mvt": METHODS["optimal_robust+mvt"],
    "glt": METHODS["potter+glt"],
    "glr": {"parity_design": "optimal_robust", "detector": "glr"},
}
#: experiments (d) and (e), isolation: the paper's methods and the sequential detector glr
#: (its change-time mean isolates, as MVT's window does)
ISOLATION_METHODS: dict[str, dict[str, str]] = {
    **METHODS, "optimal_robust+glr": SEQUENTIAL_METHODS["glr"]}
#: experiment (f)'s arrays and their keys in results.json (the dodecahedron's is "f")
SEQUENTIAL_KEYS: dict[str, str] = {"dodecahedron6": "f", "cone5": "f_cone5"}
COMP_OFF = ", compensation off"  # the suffix of a method run without compensation
GLT_NAME, MVT_NAME = METHODS


@dataclass(frozen=True)
class Settings:
    """The definitions the paper leaves out, and the Monte Carlo's size and seed."""

    rate_hz: float = 200.0
    window: int = 50
    false_alarm: float = 1e-8
    detection_probability: float = 0.9
    horizon_windows: float = 2.0
    runs: int = 100
    seed: int = 0
    sigma: float = SIGMA
    #: experiment (f): the per-epoch false-alarm probability of every detector (one where
    #: the mean run length to a false alarm can be measured), and the cap of a healthy run
    #: in multiples of 1/sequential_false_alarm
    sequential_false_alarm: float = 1e-4
    arl0_cap_factor: float = 20.0
    #: (c), calibrated: healthy runs per method and condition that calibrate its threshold
    #: (as many again validate it), and runs per sensor of its MDF
    calibration_runs: int = 300
    calibrated_mdf_runs: int = 20

    @property
    def horizon(self) -> int:
        """Epochs after the onset in which a detection or isolation counts."""
        return max(1, int(round(self.horizon_windows * self.window)))

    @property
    def arl0_cap(self) -> int:
        """Epochs after which a healthy run of (f) without a detection is censored."""
        return max(1, int(round(self.arl0_cap_factor / self.sequential_false_alarm)))

    @property
    def rate_process_noise(self) -> float:
        """The random walk g of eq. (18) as a density: σ_g √rate, σ_g = σ per sample."""
        return self.sigma * math.sqrt(self.rate_hz)

    @property
    def limit_args(self) -> tuple[float, int, float, float]:
        """(σ, k, α, 1 − β): the arguments after H of the `limits` functions."""
        return self.sigma, self.window, self.false_alarm, self.detection_probability


#: the paper's minimum detectable faults, deg/s (section 5)
PAPER_MDF_DEG: dict[str, dict[str, list[float]]] = {
    "a": {"potter+glt": [3.6e-5, 3.6e-5, 3.9e-5, 2.7e-5, 9e-6, 3.9e-5]},
    "b": {"potter+glt": [3.1e-5, 2.3e-5, 2.3e-5, 2.5e-5, 2.2e-6],
          "optimal_robust+mvt": [2.6e-5, 2.4e-5, 2.4e-5, 2.6e-5, 2.2e-6]},
    "c": {"potter+glt": [3.1e-5, 1.5e-5, 1.6e-5, 1.6e-5, 1.9e-5, 2.2e-5],
          "optimal_robust+mvt": [3.0e-5, 6.0e-6, 8.0e-6, 1.9e-5, 1.9e-6, 6.0e-6]},
}
#: the paper's GLT isolation functions DFI_1..6 ((deg/s)^2 as printed), cases (d) and (e)
PAPER_DFI: dict[str, list[float]] = {
    "d": [3.36065e-10, 1.73196e-10, 6.81251e-11, 1.25699e-10, 2.59862e-11, 1.06689e-11],
    "e": [9.64598e-11, 7.56961e-13, 1.93368e-10, 7.01055e-11, 3.11012e-12, 2.41300e-10],
}
#: the cases (d) and (e): faulty sensors and their bias steps, in units of σ (for (e): 40σ and
#: 32σ; equal magnitudes are truly ambiguous with {gyro_2, gyro_6} on this array)
CASES: dict[str, tuple[tuple[str, ...], tuple[float, ...]]] = {
    "d": (("gyro_1",), (20.0,)),
    "e": (("gyro_1", "gyro_4"), (40.0, 32.0)),
}
#: fault sizes (σ of the first faulty sensor, the others scaled as in CASES) of the isolation
#: curves; they include the sizes of CASES
ISOLATION_SIZES: dict[str, tuple[float, ...]] = {
    "d": (1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 5.0, 7.0, 10.0, 20.0),
    "e": (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0),
}
#: fault sizes (σ) of the detection-delay curve, gyro_1 of the dodecahedron
DELAY_SIZES = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 15.0, 20.0)
DELAY_CAP_WINDOWS = 40  # a run without detection after this many windows is censored
#: fault sizes (σ) of the sequential experiment (f), on SEQUENTIAL_SENSOR of each array
SEQUENTIAL_SIZES = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
SEQUENTIAL_SENSOR = 0  # gyro_1, as (a)'s delay
OUTCOMES = ("correct", "wrong", "ambiguous", "incomplete", "undecided", "missed")
#: the array and the fault onset (s) of the cases (d) and (e)
CASE_GEOMETRY = "dodecahedron6"
CASE_FAULT_START = 1.25


@dataclass(frozen=True)
class Experiment:
    """One of (a)–(c): a geometry, the sensor errors, when the fault starts, the methods."""

    key: str
    title: str
    geometry: str
    errors: bool
    fault_start: float
    variants: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]


def _variants(compensation: Sequence[str]) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    out = []
    for comp in compensation:
        for name, params in METHODS.items():
            # the paper's uncompensated test: no widening (parity_widening auto would widen
            # each direction by the priors; the calibrated comparison has that one)
            extra = {"compensation": comp, "parity_widening": "max_eigenvalue"} \
                if comp == "off" else {"compensation": comp} if comp != "auto" else {}
            suffix = COMP_OFF if comp == "off" else ""
            out.append((name + suffix, tuple(sorted({**params, **extra}.items()))))
    return tuple(out)


MDF_EXPERIMENTS: dict[str, Experiment] = {
    "a": Experiment("a", "six gyros (dodecahedron), no sensor errors", "dodecahedron6", False,
                    1.25, _variants(["auto"])),
    "b": Experiment("b", "five gyros on a cone, no sensor errors", "cone5", False, 1.25,
                    _variants(["auto"])),
    "c": Experiment("c", "six gyros with the paper's sensor errors, compensation on and off",
                    "dodecahedron6", True, 3.0, _variants(["on", "off"])),
}


def settings_json(settings: Settings) -> dict[str, Any]:
    """The settings as results.json records them, with the definitions they rest on."""
    d = asdict(settings)
    d.update({
        "horizon_samples": settings.horizon,
        "window_test_false_alarm": settings.false_alarm / 2.0,
        "physical_limit": "b_min = (z_{a/2} + z_b) sigma / sqrt(k (1 - A_jj)), a = "
                          "false_alarm/2 (the window test's share), b = 1 - detection_probability",
        "motion": "Earth rate (45 deg latitude) plus a random walk of sigma per sample (eq. 18)",
        "rate_process_noise": settings.rate_process_noise,
        "mdf_definition": "smallest bias step detected within the horizon with the detection "
                          "probability (isolation_mdf: correctly isolated), bisection per run "
                          "with common random numbers",
    })
    return d
