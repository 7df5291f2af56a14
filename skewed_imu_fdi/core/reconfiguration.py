"""Reconfiguration: the body rate from the healthy sensors and the redundancy mode."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: redundancy modes by number of healthy sensors (DESIGN.md, 'Reconfiguration'); with
#: sensor_groups, by the groups the healthy sensors form (k IMUs of 3 axes: 4 or more isolate
#: two, 3 one, 2 detect)
MODES = {
    "double_isolation": "6 or more healthy: detects and isolates one or two faults",
    "single_isolation": "5 healthy: detects and isolates one fault",
    "detection_only": "4 healthy: detects a fault, cannot isolate it",
    "no_redundancy": "3 healthy: rate available, faults cannot be detected",
    "no_rate": "fewer than 3 healthy: no rate",
}
#: the same with sensor_groups (the axes of an IMU fail together)
GROUPED_MODES = {
    "double_isolation": "any two groups out leave a parity relation: detects and isolates "
                        "the faults of one or two groups",
    "single_isolation": "any one group out leaves a parity relation: detects and isolates "
                        "the fault of one group",
    "detection_only": "a group out leaves no parity relation: detects a fault, cannot tell "
                      "which group",
    "no_redundancy": MODES["no_redundancy"],
    "no_rate": MODES["no_rate"],
}


def mode_text(mode: str, grouped: bool = False) -> str:
    """What a redundancy mode means, in the terms of the array (sensors or groups)."""
    return (GROUPED_MODES if grouped else MODES)[mode]


def redundancy_mode(healthy: int, group_sizes: Sequence[int] | None = None,
                    isolable: int | None = None) -> str:
    """The mode of `healthy` sensors in groups of `group_sizes` healthy sensors (None: each
    sensor its own group). A fault of group j is isolated from one of group i when the
    sensors left without i keep enough parity relations to see every direction of j's
    fault: healthy − s_i − 3 ≥ s_j, for every two groups (single isolation), and with a
    second group k out as well, healthy − s_i − s_k − 3 ≥ s_j (double isolation). Each
    sensor its own group gives the counts' table (5: single, 6: double). `isolable` (the
    geometry's own count, `isolability.isolable_faults`) caps it: two gyros on one axis
    leave nothing to isolate whatever their number."""
    if healthy < 3:
        return "no_rate"
    if healthy == 3:
        return "no_redundancy"
    cap = 2 if isolable is None else isolable
    sizes = sorted(group_sizes or [1] * healthy, reverse=True)
    if cap >= 2 and len(sizes) >= 3 and healthy - sizes[0] - sizes[1] - 3 >= sizes[2]:
        return "double_isolation"
    if cap >= 1 and len(sizes) >= 2 and healthy - sizes[0] - 3 >= sizes[1]:
        return "single_isolation"
    return "detection_only"


class LeastSquaresRate:
    """ω̂ = (H_hᵀH_h)⁻¹ H_hᵀ r_h with covariance σ² (H_hᵀH_h)⁻¹ over the healthy rows h."""

    def __init__(self, H_healthy: np.ndarray, sigma: float) -> None:
        self.available = H_healthy.shape[0] >= 3 and np.linalg.matrix_rank(H_healthy) == 3
        if self.available:
            info = H_healthy.T @ H_healthy
            self.info_inv = np.linalg.inv(info)
            self.gain = self.info_inv @ H_healthy.T
            self.covariance = sigma * sigma * self.info_inv
        else:
            self.info_inv = self.gain = self.covariance = None


#: a set of axes whose information matrix is worse conditioned than this gives no rate
MAX_CONDITION = 1e8


def rate_through(A: np.ndarray, y: np.ndarray,
                 sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """ω̂ = (AᵀA)⁻¹ Aᵀ y through the axes A of the sensors at hand (rows of y), with the
    noise covariance σ² (AᵀA)⁻¹ and the gain A⁺; None when they do not span the space
    (condition number of AᵀA above MAX_CONDITION, or not finite)."""
    info = A.T @ A
    try:
        if not np.linalg.cond(info) < MAX_CONDITION:
            return None
    except np.linalg.LinAlgError:  # not finite
        return None
    info_inv = np.linalg.inv(info)
    A_pinv = info_inv @ A.T
    return A_pinv @ y, sigma**2 * info_inv, A_pinv
