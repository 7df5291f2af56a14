"""What evaluate's experiments and their report (evaluate_report) both need: the settings the
paper leaves out, the methods compared, and the experiments' keys."""

from __future__ import annotations

import math
from dataclasses import dataclass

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
