"""The physical limits the harnesses measure the FDI against (DESIGN.md, 'Detection limit'):
the smallest bias a window of k epochs detects, and isolates, at a false-alarm rate and a
power, and Lorden's bound on the delay of its detection."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from ..core.geometry import projection

POWER = 0.9  # detection probability at the limit


def physical_limit(share: np.ndarray, sigma: float, k: int, false_alarm: float,
                   power: float = POWER) -> np.ndarray:
    """(z_{a/2} + z_b) sigma / sqrt(k share): the smallest bias a two-sided mean test of k
    samples that sees the share `share` of it detects with probability `power`, at
    a = false_alarm / 2 (the engine gives half of its false-alarm probability to the window
    test, half to the snapshot test)."""
    z = stats.norm.isf(false_alarm / 4.0) + stats.norm.isf(1.0 - power)
    return z * sigma / np.sqrt(k * np.asarray(share))


def detection_limit(H: np.ndarray, sigma: float, k: int, false_alarm: float,
                    power: float = POWER) -> np.ndarray:
    """b_min,j = (z_{a/2} + z_b) sigma / sqrt(k (1 - A_jj)) per sensor of H (DESIGN.md):
    the physical limit at the share 1 - A_jj of a fault on j that reaches parity space."""
    return physical_limit(1.0 - np.diag(projection(H)), sigma, k, false_alarm, power)


def isolation_shares(H: np.ndarray) -> np.ndarray:
    """s_j = min over i != j of 1 - A^(-i)_jj: the share of a fault on j that reaches the
    parity space of the hypothesis 'without i' hardest to reject (0: not isolable)."""
    n = H.shape[0]
    out = np.zeros(n)
    for f in range(n):
        shares = []
        for i in range(n):
            if i == f:
                continue
            keep = [x for x in range(n) if x != i]
            if len(keep) <= 3:
                shares.append(0.0)
                continue
            k = keep.index(f)
            shares.append(max(0.0, 1.0 - float(projection(H[keep])[k, k])))
        out[f] = min(shares)
    return out


def isolation_limit(H: np.ndarray, sigma: float, k: int, false_alarm: float,
                    power: float = POWER) -> np.ndarray:
    """The same limit for isolation: every test but the faulty sensor's must reject, and the
    hardest one sees the share s_j of the fault (`isolation_shares`); inf where s_j = 0."""
    s = isolation_shares(H)
    with np.errstate(divide="ignore"):
        return np.where(s > 0, physical_limit(np.maximum(s, 1e-300), sigma, k, false_alarm,
                                              power), np.inf)


def lorden_bound(size: float, share: float, sigma: float, false_alarm: float) -> float:
    """Lorden's bound on the mean detection delay of a bias `size`, in samples: ln(ARL0)/KL,
    KL = b^2 share / (2 sigma^2) per sample (share: 1 - A_jj), ARL0 = 1/false_alarm."""
    return lorden_bound_at(size, share, sigma, 1.0 / false_alarm)


def lorden_bound_at(size: float, share: float, sigma: float, arl0: float) -> float:
    """Lorden's bound ln(ARL0)/KL, in samples, at a mean run length to a false alarm `arl0`
    (epochs; a measured one, say), KL = b^2 share / (2 sigma^2) per sample: no detector
    whose ARL0 is at least `arl0` detects a bias `size` faster on average, asymptotically."""
    kl = size * size * share / (2.0 * sigma**2)
    return math.log(arl0) / kl
