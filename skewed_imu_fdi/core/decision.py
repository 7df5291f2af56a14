"""Decision tests on the windowed parity mean: GLT and MVT, and the hypothesis bank.

For an active sensor set the bank stacks, for every fault hypothesis S (the empty set for
detection, single and pair exclusions for isolation), an orthonormal basis P_S of the
parity space of the sensors not in S. With the window mean r̄ of the compensated readings,

    T_S = k ‖P_S r̄‖² / σ²  ~  χ²(n_a − |S| − 3)   when exactly S is faulty,

the mean value test of eqs. (8)–(10) in vector form; for |S| = 1 and |S| = 2 its rows span
the paper's leave-one-out and leave-two-out vectors of eqs. (12) and (15), so a test that
stays quiet names the excluded sensors (the paper's figures 1–4). GLT (Daly, Gai and
Harrison 1979) detects with the same χ² on the full parity vector and isolates the sensor
maximising DFI_j = (v_jᵀ p̄)² / (v_jᵀ v_j).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special

from .isolability import isolable_faults
from .isolation import capacity, in_scope, minimal_consistent, verdict
from .parity import (
    RowSums,
    error_covariance,
    optimal_robust,
    order_by_robustness,
    potter,
    reading_error_variances,
    robust_subset_basis,
    subset_parity_basis,
)
from .reconfiguration import redundancy_mode


def hypothesis_name(sensor_ids: Sequence[str], hypothesis: Sequence[int]) -> str:
    """'all' for detection, else 'without ID[+ID]': the sensors the test is blind to."""
    if not hypothesis:
        return "all"
    return "without " + "+".join(sensor_ids[i] for i in hypothesis)


@dataclass(frozen=True)
class Decision:
    """What the tests say at one epoch."""

    detected: bool
    #: hypotheses (tuples of geometry indices) consistent with the data, smallest size first;
    #: empty when nothing is detected
    consistent: tuple[tuple[int, ...], ...]
    #: the unique smallest consistent hypothesis, or None
    isolated: tuple[int, ...] | None


def _group_members(groups: Sequence[int]) -> dict[int, tuple[int, ...]]:
    """Each group's sensors (local indices), from each sensor's group."""
    members: dict[int, tuple[int, ...]] = {}
    for i, gi in enumerate(groups):
        members[gi] = (*members.get(gi, ()), i)
    return members


def _group_hypotheses(members: dict[int, tuple[int, ...]], na: int, max_faults: int,
                      known: set[tuple[int, ...]]) -> list[tuple[int, ...]]:
    """The hypotheses of up to `max_faults` whole groups (of more than one sensor each in
    all) that leave at least 3 sensors and are not `known` already."""
    out: list[tuple[int, ...]] = []
    for count in range(1, max_faults + 1):
        for combo in itertools.combinations(sorted(members), count):
            h = tuple(sorted(i for gi in combo for i in members[gi]))
            if len(h) > count and na - len(h) >= 3 and h not in known:
                out.append(h)
                known.add(h)
    return out


def _hypotheses(na: int, max_faults: int, members: dict[int, tuple[int, ...]]
                ) -> list[tuple[int, ...]]:
    """Detection (the empty set), every set of up to `max_faults` sensors that leaves 3,
    then the groups' hypotheses."""
    hyps: list[tuple[int, ...]] = [()]
    for size in range(1, max_faults + 1):
        if na - size < 3:
            break
        hyps += list(itertools.combinations(range(na), size))
    return hyps + _group_hypotheses(members, na, max_faults, set(hyps))


def _thresholds(dof: np.ndarray, alpha: float, alpha_iso: float) -> np.ndarray:
    """χ² thresholds: detection (the first) at `alpha`, isolation at `alpha_iso`; inf for
    a hypothesis without parity rows."""
    thr = np.full(dof.size, np.inf)
    for i, d in enumerate(dof):
        if d > 0:
            thr[i] = special.chdtri(int(d), alpha if i == 0 else alpha_iso)
    return thr


def _design(Ha: np.ndarray, parity_design: str, misalignment_stddev: float,
            scale_factor_stddev: float, design_rate_stddev: Sequence[float]
            ) -> tuple[np.ndarray, np.ndarray]:
    """The detection parity matrix of the design (eqs. (3)–(7)) and the reading-error
    covariance Q it is robust to, at the design's rates (default: the same on every axis;
    a bias adds the same variance to every sensor, so it changes no direction's rank)."""
    na = Ha.shape[0]
    Omega = np.diag(np.asarray(design_rate_stddev, dtype=float) ** 2) \
        if len(design_rate_stddev) else None
    Q = error_covariance(Ha, misalignment_stddev, scale_factor_stddev, Omega)
    if na <= 3:
        return np.zeros((0, na)), Q
    return (potter(Ha) if parity_design == "potter" else optimal_robust(Ha, uncertainty=Q)), Q


def design_directions(Ha: np.ndarray, *, parity_design: str = "optimal_robust",
                      misalignment_stddev: float = 0.0, scale_factor_stddev: float = 0.0,
                      design_rate_stddev: Sequence[float] = (), parity_dimensions: int = 0
                      ) -> tuple[np.ndarray, np.ndarray, int]:
    """The parity directions a bank tests for the sensors of `Ha`: the design's detection
    matrix, its m = `parity_dimensions` most robust rows when that keeps fewer; with the
    error covariance Q it was designed for and the design's own number of rows."""
    V, Q = _design(Ha, parity_design, misalignment_stddev, scale_factor_stddev,
                   design_rate_stddev)
    rows = V.shape[0]
    if 0 < parity_dimensions < rows:  # the m most robust: optimal_robust orders them so
        V = V[:parity_dimensions]
    return V, Q, rows


def _blocks(Ha: np.ndarray, V: np.ndarray, Q: np.ndarray, hyps: list[tuple[int, ...]], *,
            reduced: bool, per_direction: bool) -> list[np.ndarray]:
    """Each hypothesis' parity rows: V for detection, then the parity space of the sensors
    it leaves (within V's directions when parity_dimensions keeps fewer); for per-direction
    widening, each in the eigenbasis of its own error covariance."""
    if reduced:
        blocks = [V] + [robust_subset_basis(V, h) for h in hyps[1:]]
    else:
        blocks = [V] + [subset_parity_basis(Ha, h) for h in hyps[1:]]
    if per_direction:
        blocks = [V] + [order_by_robustness(b, Q)[0] for b in blocks[1:]]
    return blocks


#: what the tests say when nothing is detected (shared: a Decision is immutable)
NO_DECISION = Decision(False, (), None)


class HypothesisBank:
    """Parity bases and thresholds of every hypothesis for one active sensor set.

    Attributes
    ----------
    active : tuple of int
        The active sensors (geometry indices); `n_active` of them.
    V : ndarray (r × n_active)
        The detection parity matrix (rows: parity components).
    design_rows : int
        The parity directions the design has (before parity_dimensions keeps fewer).
    hypotheses : tuple of tuple of int
        Every hypothesis as the sensors it excludes (geometry indices); the first, (), is
        the detection test.
    dof, sizes, events : ndarray of int
        Per hypothesis: its parity rows (degrees of freedom), its sensors, the failures
        (groups) it takes.
    index : dict
        Each hypothesis' position.
    stacked, effective : ndarray (rows × n_active)
        Every hypothesis' parity rows one below the other: nominal, and blind to the
        estimated axes (`set_effective_axes`).
    base_thresholds, thresholds : ndarray
        Per hypothesis its χ² threshold, and that times `threshold_scale`.
    threshold_scale : float
        threshold_scale.
    isolable : int or None
        How many simultaneous faults the tested directions isolate (None with groups).
    mode : str
        The redundancy mode of the active set.
    scope : ndarray of bool
        The hypotheses the consistent-sets isolation weighs.
    grouped : bool
        The active set has sensor groups.
    """

    def __init__(
        self,
        H: np.ndarray,
        active: tuple[int, ...],
        *,
        max_faults: int,
        false_alarm_probability: float,
        isolation_probability: float,
        parity_design: str = "optimal_robust",
        misalignment_stddev: float = 0.0,
        scale_factor_stddev: float = 0.0,
        groups: Sequence[int] | None = None,
        parity_dimensions: int = 0,
        widening: str = "max_eigenvalue",
        design_rate_stddev: Sequence[float] = (),
        bias_stddev: float = 0.0,
        threshold_scale: float = 1.0,
    ) -> None:
        self.active = tuple(active)
        na = len(self.active)
        Ha = H[list(self.active)]
        #: the nominal axes, the error priors (for per-direction widening without a filter)
        self._priors = (Ha, misalignment_stddev, scale_factor_stddev, bias_stddev)
        V, Q, rows = design_directions(
            Ha, parity_design=parity_design, misalignment_stddev=misalignment_stddev,
            scale_factor_stddev=scale_factor_stddev, design_rate_stddev=design_rate_stddev,
            parity_dimensions=parity_dimensions)
        self.design_rows = rows
        reduced = V.shape[0] < rows
        self.V = V
        # sensor_groups: a group of sensors that fail together is one more hypothesis (and
        # pairs of groups); `events` counts the groups a hypothesis touches, the failures it
        # takes (without groups, its size)
        g = list(range(na)) if groups is None else [int(groups[a]) for a in self.active]
        members = _group_members(g)
        hyps = _hypotheses(na, max_faults, members)
        grouped = groups is not None and len(members) < na
        self._set_groups(g, members, hyps, grouped=grouped)
        blocks = _blocks(Ha, V, Q, hyps, reduced=reduced,
                         per_direction=widening == "per_direction")
        self.hypotheses: tuple[tuple[int, ...], ...] = tuple(
            tuple(self.active[i] for i in h) for h in hyps
        )
        self.dof = np.array([b.shape[0] for b in blocks], dtype=int)
        self.stacked = np.vstack(blocks) if any(b.size for b in blocks) else np.zeros((0, na))
        self._sums = RowSums(self.dof)
        self.base_thresholds = _thresholds(self.dof, false_alarm_probability,
                                           isolation_probability or false_alarm_probability)
        self.set_threshold_scale(threshold_scale)
        # GLT isolation: the squared columns v_j of the detection matrix, (V Vᵀ)⁻¹
        self._glt = (np.sum(V * V, axis=0) if V.size else np.zeros(na),
                     np.linalg.inv(V @ V.T) if V.shape[0] else np.zeros((0, 0)))
        self._set_scope(None if groups is None else [len(m) for m in members.values()])
        #: a group whose exclusion leaves no parity relation: it explains every alarm, so
        #: no sensor outside it can be isolated (two IMUs detect, never isolate)
        untestable = bool(grouped and np.any(
            (self.events == 1) & (self.sizes > 1) & (self.dof == 0)))
        self._groups = (self._groups[0], self._groups[1], untestable)
        masks = np.ones((len(hyps), na))  # 0 on each hypothesis' sensors
        masks[self._row_of(hyps), [i for h in hyps for i in h]] = 0.0
        #: what `set_effective_axes` blinds each row with: the masks, each row's hypothesis
        self._blind = (masks, np.repeat(np.arange(len(hyps)), self.dof))
        self.effective = self.stacked

    @property
    def n_rows(self) -> int:
        """The stacked parity rows of every hypothesis."""
        return self.stacked.shape[0]

    @property
    def can_detect(self) -> bool:
        return bool(self.dof[0] > 0)

    @property
    def n_active(self) -> int:
        return len(self.active)

    @property
    def sizes(self) -> np.ndarray:
        """Per hypothesis, how many sensors it excludes."""
        return np.array([len(h) for h in self.hypotheses], dtype=int)

    @property
    def grouped(self) -> bool:
        """The active set has sensor groups (fewer groups than sensors)."""
        return self._groups[1]

    @staticmethod
    def _row_of(hyps: list[tuple[int, ...]]) -> list[int]:
        """The hypothesis index of each of their sensors, flattened (for the masks)."""
        return [k for k, h in enumerate(hyps) for _ in h]

    def set_threshold_scale(self, scale: float) -> None:
        """Every test's threshold `scale` times its χ² threshold (threshold_scale)."""
        self.threshold_scale = scale
        self.thresholds = self.base_thresholds if scale == 1.0 else self.base_thresholds * scale

    def _set_scope(self, group_sizes: list[int] | None) -> None:
        #: each hypothesis' index
        self.index = {h: i for i, h in enumerate(self.hypotheses)}
        #: the redundancy mode of the active set (`reconfiguration.redundancy_mode`)
        #: how many simultaneous faults the tested directions isolate (None with groups:
        #: a group's columns are judged together)
        self.isolable = None if group_sizes is not None else isolable_faults(self.V)
        self.mode = redundancy_mode(self.n_active, group_sizes, self.isolable)
        #: the hypotheses the consistent-sets isolation weighs (`isolation.in_scope`): as
        #: many failures as the mode isolates and the directions tested allow (m of them
        #: isolate m − 1: parity_dimensions)
        self.scope = in_scope(self.hypotheses, self.events,
                              min(capacity(self.mode), self.V.shape[0] - 1))

    def _set_groups(self, g: list[int], members: dict[int, tuple[int, ...]],
                    hyps: list[tuple[int, ...]], *, grouped: bool) -> None:
        """The groups' attributes: per hypothesis the failures (groups) it takes, and per
        active sensor (geometry index) its group's active sensors."""
        #: per hypothesis, how many groups (failures) it takes
        self.events = np.array([len({g[i] for i in h}) for h in hyps], dtype=int)
        #: per active sensor, its group's active sensors; whether there are groups; whether
        #: a group's exclusion leaves no parity relation (set once the blocks are known)
        self._groups = ({self.active[i]: tuple(self.active[j] for j in members[gi])
                         for i, gi in enumerate(g)}, grouped, False)

    def set_effective_axes(self, A: np.ndarray | None) -> None:
        """Make every hypothesis' parity blind to the estimated effective axes A (n_a×3).

        Row block S becomes P_S (I − E_R Ã_R⁺) with E = A − H and Ã_R the rows of A not in S:
        it annihilates Ã_R exactly, so a rate seen through misaligned, mis-scaled axes does
        not leak into parity, while the basis stays the nominal one (window sums of parity
        values computed before and after a recalibration remain comparable).
        """
        if A is None or not self.n_rows:
            self.effective = self.stacked
            return
        masks, row_hypothesis = self._blind
        E = A - self._priors[0]
        At = masks[:, :, None] * A[None]  # n_h × n_a × 3, rows of S zeroed
        Att = np.transpose(At, (0, 2, 1))
        try:  # Ã_R⁺ = (Ã_RᵀÃ_R)⁻¹Ã_Rᵀ, batched: far cheaper than an SVD per hypothesis
            M = np.linalg.solve(Att @ At, Att)  # n_h × 3 × n_a
        except np.linalg.LinAlgError:  # a remaining set that does not span 3-D
            M = np.linalg.pinv(At)
        PE = self.stacked @ E  # rows × 3
        corr = np.einsum("rk,rkj->rj", PE, M[row_hypothesis])
        self.effective = self.stacked - corr

    def column_shares(self) -> np.ndarray:
        """Per hypothesis and active sensor, the squared norm of the sensor's column in the
        hypothesis' parity rows: how much of a fault on it the hypothesis' test sees."""
        return self._sums.matrix @ (self.effective * self.effective)

    def project(self, r: np.ndarray) -> np.ndarray:
        """Stacked parity values of every hypothesis for readings r (active sensors)."""
        return self.effective @ r

    def prior_row_uncertainty(self, w: np.ndarray, sigma: float) -> np.ndarray:
        """Each stacked row's error variance at the rate w under the error priors of eq. (16)
        (misalignment, scale factor, bias), in units of σ²: Σ_i v_ri² q_i(w)
        (`reading_error_variances`), the per-direction widening without compensation."""
        Ha, misalignment, scale_factor, bias = self._priors
        q = reading_error_variances(Ha, w, misalignment, scale_factor, bias)
        return (self.stacked * self.stacked) @ q / (sigma * sigma)

    def statistics(
        self, z_mean: np.ndarray, k: int, sigma: float,
        uncertainty: float | np.ndarray = 0.0
    ) -> np.ndarray:
        """T_S for every hypothesis from the window mean of the stacked parity values.

        `uncertainty` (in units of σ², the largest eigenvalue of the parity covariance of
        the compensation error) widens the tests: the mean of k samples then has variance at
        most σ²(1/k + uncertainty) in every parity direction, so T_S stays below χ². An
        array (one per stacked row: parity_widening per_direction) widens each direction by
        its own error variance: T_S = Σ_r k z̄_r² / (σ²(1 + k c_r)).
        """
        sums = self._sums
        if isinstance(uncertainty, np.ndarray):
            sq = z_mean * z_mean / (1.0 + k * uncertainty)
            return (sums.of(sq) if sums.reduce else sums.matrix @ sq) * (k / (sigma * sigma))
        scale = k / (sigma * sigma * (1.0 + k * uncertainty))
        sq = z_mean * z_mean
        return (sums.of(sq) if sums.reduce else sums.matrix @ sq) * scale

    def statistics_many(self, z_means: np.ndarray, k: np.ndarray | int, sigma: float,
                        uncertainty: np.ndarray | float = 0.0) -> np.ndarray:
        """`statistics` for each row of `z_means` (B × rows) at once, with per-row k and
        uncertainty (B × hypotheses; equal to the row-by-row values to rounding)."""
        k = np.asarray(k, dtype=float)
        scale = k / (sigma * sigma * (1.0 + k * uncertainty))
        return self._sums.of_many(z_means * z_means) * np.reshape(scale, (-1, 1))

    def detection_statistics_many(self, z_means: np.ndarray, k: np.ndarray | int,
                                  sigma: float, uncertainty: np.ndarray | float = 0.0
                                  ) -> np.ndarray:
        """The detection test's statistic (hypothesis 0) for each row of `z_means` (B ×
        its rows: the first dof[0] stacked rows), as `statistics_many` gives it (B,)."""
        k = np.asarray(k, dtype=float)
        return np.einsum("ij,ij->i", z_means, z_means) * (
            k / (sigma * sigma * (1.0 + k * uncertainty)))

    def parity_mean(self, z_mean: np.ndarray) -> np.ndarray:
        """p̄ of the detection matrix (the first block)."""
        return z_mean[: self.dof[0]]

    def glt_dfi(self, z_mean: np.ndarray, k: int, sigma: float) -> np.ndarray:
        """DFI_j = (v_jᵀ p̄)² / (v_jᵀ v_j) for each active sensor, scaled by k/σ²."""
        p = self.parity_mean(z_mean)
        colnorm2, VVt_inv = self._glt
        proj = self.V.T @ (VVt_inv @ p) if p.size else np.zeros(self.n_active)
        with np.errstate(divide="ignore", invalid="ignore"):
            dfi = np.where(colnorm2 > 0, proj**2 / colnorm2, 0.0)
        return dfi * (k / (sigma * sigma))

    def glt_dfi_many(self, z_means: np.ndarray, k: np.ndarray, sigma: float) -> np.ndarray:
        """`glt_dfi` of each row of `z_means` (B × at least dof[0] rows; k per row): B × n_a,
        equal to the row-by-row values to rounding."""
        P = z_means[:, : self.dof[0]]
        if not P.size:
            return np.zeros((z_means.shape[0], self.n_active))
        colnorm2, VVt_inv = self._glt
        proj = (P @ VVt_inv.T) @ self.V
        with np.errstate(divide="ignore", invalid="ignore"):
            dfi = np.where(colnorm2 > 0, proj**2 / colnorm2, 0.0)
        return dfi * (np.asarray(k, dtype=float) / (sigma * sigma))[:, None]

    def decide_mvt(self, rejected: np.ndarray) -> Decision:
        """Detection by the full test; isolation by the smallest consistent hypotheses.

        `rejected[i]` says whether hypothesis i's test exceeds its threshold (in any of the
        engine's windows). Tests without a parity relation left (χ² with 0 degrees of
        freedom) cannot reject, so they count as consistent: with four sensors every single
        fault explains the data, which is the honest answer 'ambiguous'.
        """
        if not self.can_detect or not rejected[0]:
            return NO_DECISION
        ok = ~rejected
        ok[0] = False
        for size in range(1, int(self.events.max(initial=0)) + 1):
            idx = np.flatnonzero(ok & (self.events == size))
            if idx.size:
                cons = tuple(self.hypotheses[i] for i in idx)
                return Decision(True, cons, self._least(cons))
        return Decision(True, (), None)

    def decide_sets(self, rejected: np.ndarray) -> Decision:
        """Detection by the full test; isolation by the minimal consistent hypotheses in
        scope (`isolation.minimal_consistent`): `consistent` holds them, `isolated` what
        every one of them blames (None when that is nothing)."""
        if not self.can_detect or not rejected[0]:
            return NO_DECISION
        minimal = minimal_consistent(self.hypotheses, self.scope & ~rejected)
        return Decision(True, minimal, verdict(minimal, self.active).exclude or None)

    def _least(self, cons: tuple[tuple[int, ...], ...]) -> tuple[int, ...] | None:
        """The hypothesis the others of `cons` (as many failures each) all contain, or None
        (ambiguous). Without groups hypotheses of one size never contain each other: it is
        the only one. With groups, an axis of an IMU is consistent when its IMU is: the axis
        is excluded, keeping the others; a hypothesis of another IMU makes it ambiguous."""
        if len(cons) == 1:
            return cons[0]
        if not self.grouped:
            return None
        least = min(cons, key=len)
        s = set(least)
        if not all(s <= set(h) for h in cons):
            return None
        # two or more axes of one IMU failing: the IMU is failing (it fails as a unit more
        # often than its axes do), so all of it goes, when that is consistent too
        whole = set()
        for a in least:
            group = self._groups[0][a]
            whole |= set(group) if len(s & set(group)) > 1 else {a}
        if whole != s:
            grown = tuple(sorted(whole))
            if grown in cons:
                return grown
        return least

    def decide_glt(self, rejected: np.ndarray, dfi: np.ndarray) -> Decision:
        """GLT: detect with the full test, isolate argmax DFI (a single-fault rule)."""
        if not self.can_detect or not rejected[0]:
            return NO_DECISION
        if self.n_active < 5 or self._groups[2]:
            # four sensors: DFI would name a sensor, but parity cannot tell them apart (nor
            # a sensor from a group whose exclusion leaves no parity: two IMUs)
            cons = tuple((a,) for a in self.active)
            return Decision(True, cons, None)
        j = int(np.argmax(dfi))
        return Decision(True, ((self.active[j],),), (self.active[j],))


@dataclass(frozen=True, slots=True)
class EpochDecision:
    """The decision of one epoch's two tests, the window's and its own (`decide_epoch`)."""

    decision: Decision
    #: the window test alarms (an isolation it calls for needs confirm_epochs; one the
    #: epoch's own test alone calls for must outlast a glitch)
    window_alarm: bool
    #: this epoch alone alarms and the window does not (MVT): its own decision, for the
    #: intermittent count; else None
    spike: Decision | None = None
    #: GLT's isolation functions (None for MVT)
    dfi: np.ndarray | None = None


#: an epoch whose detection test accepts (MVT): nothing detected, no alarm, no spike
QUIET = EpochDecision(NO_DECISION, False)


def decide_epoch(bank: HypothesisBank, detector: str, *, window: np.ndarray,
                 snapshot: np.ndarray, z_mean: np.ndarray, z: np.ndarray, k: int, sigma: float,
                 windowed: bool, snapshot_test: bool, sets: bool = False) -> EpochDecision:
    """The decision (GLT or MVT, eqs. (8)–(15)) on the window test `window` (T of the window
    mean `z_mean` of k epochs) and this epoch's own `snapshot` (T of `z`), per hypothesis.

    A test rejects when either statistic exceeds its threshold; the snapshot counts with
    `snapshot_test`, and alone while the window does not (`windowed` False: while
    calibrating the window holds residuals of earlier, worse estimates than the uncertainty
    now widening the tests, so only this epoch's own test is fair). GLT's DFI come from the
    window mean when the window alarms (or is the only test), else from this epoch.
    """
    thr = bank.thresholds
    use_snapshot = snapshot_test or not windowed
    window_alarm = windowed and window[0] > thr[0]
    snapshot_alarm = use_snapshot and snapshot[0] > thr[0]
    if detector == "mvt" and not window_alarm and not snapshot_alarm:
        return QUIET  # the detection test accepts: nothing else to say (the usual epoch)
    rejected = thr < window if windowed else np.zeros(window.size, dtype=bool)
    if use_snapshot:
        rejected |= thr < snapshot
    spike = None
    decide = bank.decide_sets if sets else bank.decide_mvt
    if snapshot_alarm and (detector == "mvt" or sets) and not window_alarm:
        # this epoch alone alarms, the window does not: a spike, or one of many
        spike = decide(thr < snapshot)
    if detector == "glt":
        use_window = windowed and (not use_snapshot or window[0] > thr[0])
        dfi = bank.glt_dfi(z_mean, k, sigma) if use_window else bank.glt_dfi(z, 1, sigma)
        d = decide(rejected) if sets else bank.decide_glt(rejected, dfi)
        return EpochDecision(d, window_alarm, spike, dfi)
    return EpochDecision(decide(rejected), window_alarm, spike)


def decide_glr_epoch(bank: HypothesisBank, *, alarm: bool, lasting: bool,
                     window: np.ndarray | None, snapshot: np.ndarray, windowed: bool,
                     snapshot_test: bool, sets: bool = False) -> EpochDecision:
    """The decision of the GLR detector (`core/glr.py`) and this epoch's own test: `alarm`
    says whether the GLR statistic exceeds its threshold, `lasting` whether its change time
    lies further back than a glitch can last; `window` holds every hypothesis' statistic on
    the mean since that change time, which isolates (MVT's consistent hypotheses, eqs.
    (12)–(15), at that adaptive window). The snapshot counts as in `decide_epoch` (the
    engine passes `snapshot_test` False: it counts only while the GLR does not run, during
    the start-up calibration). An alarm that is not lasting is treated as the snapshot's: an
    isolation it calls for must outlast a glitch, and it is a spike for the intermittent
    count."""
    thr = bank.thresholds
    use_snapshot = snapshot_test or not windowed
    alarm = windowed and alarm
    window_alarm = alarm and lasting
    snapshot_alarm = use_snapshot and snapshot[0] > thr[0]
    if not alarm and not snapshot_alarm:
        return QUIET
    if alarm and window is not None:
        rejected = thr < window
        rejected[0] = True
    else:
        rejected = np.zeros(snapshot.size, dtype=bool)
    if use_snapshot:
        rejected |= thr < snapshot
    decide = bank.decide_sets if sets else bank.decide_mvt
    spike = None
    if not window_alarm and (snapshot_alarm or alarm):
        spike = decide(rejected)
    return EpochDecision(decide(rejected), window_alarm, spike)
