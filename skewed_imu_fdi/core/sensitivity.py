"""What a configuration costs before it runs: the smallest fault its window test detects
(said at start-up when a setting removes much of the FDI's sensitivity), and the largest
array the hypothesis bank is built for (refused above it, before anything is allocated).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from scipy import optimize, stats

from .config import ConfigError
from .geometry import Geometry

#: the detection probability the MDF is stated at (the paper's and the evaluation's 0.9)
MDF_POWER = 0.9
#: threshold_scale above this is said at start-up, with the MDF it implies
SCALE_WARNING = 2.0

#: the largest array the FDI is built for, per max_simultaneous_faults: the hypothesis bank
#: holds every fault set of up to that many sensors, Σ C(n, s) tests of about n − 3 − s rows
#: each (memory and build time measured in docs/performance.md, 'Array size')
MAX_SENSORS: dict[int, int] = {1: 64, 2: 32, 3: 16}


def window_mdf(parity_rows: int, window: int, alpha: float, scale: float,
               visibility: float, power: float = MDF_POWER) -> float:
    """The smallest bias (in σ of one sample) on a sensor of fault visibility 1 − A_jj that
    the window test of `window` epochs (χ² with `parity_rows` degrees of freedom, threshold
    `scale` times its quantile at `alpha`) detects with probability `power`: the mean of k
    epochs carries the non-centrality k b² (1 − A_jj) / σ² (eqs. (8)–(10))."""
    thr = scale * float(stats.chi2.isf(alpha, parity_rows))

    def short(lam: float) -> float:
        return float(stats.ncx2.sf(thr, parity_rows, lam)) - power

    hi = (math.sqrt(thr) + 10.0) ** 2
    lam = optimize.brentq(short, 1e-9, hi) if short(1e-9) < 0 else 0.0
    return math.sqrt(lam / (window * visibility))


def sensitivity_cost(values: Mapping[str, Any], geometry: Geometry) -> tuple[str, ...]:
    """A start-up warning when threshold_scale is above SCALE_WARNING: the window test's MDF
    on the least visible sensor with it, beside the MDF at threshold_scale 1."""
    scale = float(values["threshold_scale"])
    rows = geometry.n - 3
    if scale <= SCALE_WARNING or rows < 1:
        return ()
    split = 0.5 if values["snapshot_test"] else 1.0
    alpha = float(values["false_alarm_probability"]) * split
    vis = min(geometry.fault_visibility)
    if vis <= 0.0:
        return ()
    k = int(values["window"])
    now = window_mdf(rows, k, alpha, scale, vis)
    base = window_mdf(rows, k, alpha, 1.0, vis)
    sid = geometry.sensor_ids[list(geometry.fault_visibility).index(vis)]
    return (f"threshold_scale {scale:g} raises every threshold {scale:g} times: the window "
            f"test then detects (with probability {MDF_POWER:g}) a bias on {sid} from "
            f"{now:.3g} σ, against {base:.3g} σ at 1 (faults up to {now / base:.3g} times "
            "larger go unseen)",)


def check_array_size(n: int, max_faults: int) -> None:
    """Refuse, in one line, an array larger than the bank is built for."""
    limit = MAX_SENSORS.get(max_faults, min(MAX_SENSORS.values()))
    if n > limit:
        raise ConfigError(
            f"{n} sensors: at most {limit} with max_simultaneous_faults {max_faults} (the "
            f"hypothesis bank tests every set of up to {max_faults} sensors, and grows as "
            f"n^{max_faults + 1}; docs/performance.md, 'Array size')")
