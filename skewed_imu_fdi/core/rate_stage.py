"""The reconfigured rate of an epoch (section 5): from the healthy sensors through the
compensation's estimates (or the least-squares solver of the active set without them),
during a detection from the sensors no explanation blames (consistent_sets), or none as
withhold_rate_on_detection says; and, at the filter's epochs, the update the epoch leaves
pending, frozen where the epoch is suspicious."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .compensation import CompensationFilter
from .compensation_stage import Compensation, PendingUpdate
from .parity_tests import Tested

if TYPE_CHECKING:
    from .engine import FdiEngine


def epoch_rate(engine: FdiEngine, stamp_ns: int, m: np.ndarray, comp: Compensation,
               tested: Tested) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The reconfigured rate and its covariance from the healthy sensors (during a
    detection, from those no explanation blames, or none as withhold_rate_on_detection
    says); at the filter's epochs, the update it leaves pending."""
    mgmt = engine.management
    withhold = mgmt.episode.detected and engine.config.isolation.withhold_rate_on_detection
    quarantine = withhold and engine.flags.sets
    mgmt.sets.rate_from = ()
    red, stage = engine.redundancy, engine.compensation
    flt = comp.filter
    if flt is None:
        if quarantine:
            return _quarantined_rate(engine, m, stage.filter, tested)
        solver = red.design.rate_solver
        if solver.available and not withhold:
            return solver.gain @ comp.residuals[red.active_list], solver.covariance
        return None, None
    rate = cov = None
    # a sensor excluded this epoch: no rate until the filter relinearises
    relinearise = stage.lin.active != red.active
    if not relinearise and quarantine:
        rate, cov = _quarantined_rate(engine, m, flt, tested)
    elif not relinearise and not withhold:
        rate, cov = comp.rate, stage.errors.rate_covariance(comp.rate)
    if comp.linearisation is not None:
        T, T1 = tested.window, tested.snapshot
        design = red.design
        suspicious = (
            tested.decision.detected
            or mgmt.episode.detected
            or (tested.windowed and T is not None and T[0] > design.suspicion)
            or (T1 is not None and T1[0] > design.suspicion)
            or stage.whole_space_suspicious(comp.linearisation, design.whole_suspicion)
        )
        # the filter sees the set as it was tested (an exclusion applies next epoch)
        stage.pending = PendingUpdate(comp.linearisation, suspicious,
                                      tuple(red.excluded), stamp_ns)
    elif relinearise:
        stage.lin = None
    return rate, cov

def _quarantined_rate(engine: FdiEngine, m: np.ndarray, flt: CompensationFilter | None,
                      tested: Tested) -> tuple[np.ndarray | None, np.ndarray | None]:
    """During a detection (consistent_sets): the rate through the active sensors no
    explanation blames (`SetIsolation.quarantined_rate`)."""
    clear = tuple(i for i in engine.redundancy.active if i not in engine.episode.suspects)
    return engine.sets.quarantined_rate(
        clear, m, engine.sets.explained(tested.bank, tested.snapshot), engine.partial, flt,
        engine.compensation.errors, engine.sigma)
