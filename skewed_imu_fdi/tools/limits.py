"""The physical limits the harnesses measure the FDI against (DESIGN.md, 'Detection limit'):
the smallest bias a window of k epochs detects, and isolates, at a false-alarm rate and a
power, and Lorden's bound on the delay of its detection."""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy import stats

from ..core.decision import design_directions
from ..core.engine import FdiConfig
from ..core.geometry import projection
from ..core.parity import robust_subset_basis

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
    """s_j = min over the hypotheses S ∌ j in scope of 1 - A^(-S)_jj: the share of a fault on
    j that reaches the parity space of the hypothesis 'without S' hardest to reject (0: not
    isolable). In scope: every single, and every pair where a pair leaves a parity relation
    (n ≥ 6: the consistent-sets isolation excludes j only once those are rejected too)."""
    n = H.shape[0]
    out = np.zeros(n)
    sizes = (1, 2) if n >= 6 else (1,)
    for f in range(n):
        shares = []
        for S in (c for size in sizes for c in itertools.combinations(range(n), size)):
            if f in S:
                continue
            keep = [x for x in range(n) if x not in S]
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


def kept_directions(config: FdiConfig, H: np.ndarray) -> np.ndarray | None:
    """The parity directions `config` tests on the sensors of H when parity_dimensions keeps
    fewer than the design has (None: all of them, the whole parity space)."""
    V, _, rows = design_directions(
        H, parity_design=config.parity.parity_design,
        misalignment_stddev=config.model.misalignment_stddev,
        scale_factor_stddev=config.model.scale_factor_stddev,
        design_rate_stddev=config.parity.design_rate_stddev,
        parity_dimensions=config.parity.parity_dimensions)
    return V if V.shape[0] < rows else None


def design_shares(config: FdiConfig, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sensor of H, the shares of its fault that `config`'s tests see: for detection and
    for isolation (the hardest 'without i' test). With the whole parity space, the
    geometry's 1 - A_jj and s_j (`isolation_shares`); with parity_dimensions m, within the m
    directions kept: |V_m e_j|^2 and min over i != j of the part of it in the directions
    blind to i (0 where two sensors share their one direction: they cannot be told apart)."""
    V = kept_directions(config, H)
    if V is None:
        return 1.0 - np.diag(projection(H)), isolation_shares(H)
    n = H.shape[0]
    iso = np.full(n, np.inf)
    for i in range(n):
        B = robust_subset_basis(V, (i,))
        seen = np.sum(B * B, axis=0)
        for j in range(n):
            if j != i:
                iso[j] = min(iso[j], float(seen[j]))
    return np.sum(V * V, axis=0), np.where(np.isfinite(iso), iso, 0.0)


def design_limits(config: FdiConfig, H: np.ndarray, sigma: float, k: int | None = None,
                  power: float = POWER) -> tuple[np.ndarray, np.ndarray]:
    """`detection_limit` and `isolation_limit` of the parity directions `config` tests
    (`design_shares`), for a window of k epochs (default: the configuration's window) at
    its false-alarm probability; inf where the share is 0."""
    k = config.detection.window if k is None else k
    alpha = config.detection.false_alarm_probability
    det, iso = design_shares(config, H)
    with np.errstate(divide="ignore"):
        return tuple(np.where(s > 0, physical_limit(np.maximum(s, 1e-300), sigma, k,
                                                    alpha, power),
                              np.inf) for s in (det, iso))  # type: ignore[return-value]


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
