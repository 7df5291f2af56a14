"""Reconfiguration: the body rate from the healthy sensors and the redundancy mode."""

from __future__ import annotations

import numpy as np

#: redundancy modes by number of healthy sensors (DESIGN.md, 'Reconfiguration')
MODES = {
    "double_isolation": "6 or more healthy: detects and isolates one or two faults",
    "single_isolation": "5 healthy: detects and isolates one fault",
    "detection_only": "4 healthy: detects a fault, cannot isolate it",
    "no_redundancy": "3 healthy: rate available, faults cannot be detected",
    "no_rate": "fewer than 3 healthy: no rate",
}


def redundancy_mode(healthy: int) -> str:
    if healthy >= 6:
        return "double_isolation"
    if healthy == 5:
        return "single_isolation"
    if healthy == 4:
        return "detection_only"
    if healthy == 3:
        return "no_redundancy"
    return "no_rate"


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
