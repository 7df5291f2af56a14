"""What an engine's state says to its reader: the snapshot the diagnostics are made of
(:func:`engine_status`, an :class:`EngineStatus`) and the summary replay writes
(:func:`engine_summary`). Pure functions of the engine's stages."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .isolability import pair_separation, separation_text
from .parity import potter
from .parity_tests import Tested
from .results import CompensationState, EngineStatus, InputCounts, NoiseState

if TYPE_CHECKING:
    from .engine import FdiEngine


def sensor_statistics(tested: Tested, n: int, glt: bool) -> list[dict[str, float]]:
    """Per sensor: its leave-one-out statistic and threshold, and GLT's DFI (if any)."""
    out: list[dict[str, float]] = [{} for _ in range(n)]
    T = tested.statistics
    bank = tested.bank  # the bank they were computed on (not yet reduced by an exclusion
    if T.size:          # they called for)
        for h_i, h in enumerate(bank.hypotheses):
            if len(h) == 1:
                out[h[0]]["leave_out_statistic"] = float(T[h_i])
                out[h[0]]["leave_out_threshold"] = float(bank.thresholds[h_i])
    if glt and tested.dfi.size:
        for j, i in enumerate(bank.active):
            out[i]["dfi"] = float(tested.dfi[j])
    return out


def detection(engine: FdiEngine) -> tuple[float, float] | None:
    """The detector's last statistic and threshold (the GLR's for glr)."""
    glr = engine.tests.glr
    if glr is not None:
        return None if glr.state is None else glr.state[:2]
    T = engine.tested.statistics
    return (float(T[0]), float(engine.tested.bank.thresholds[0])) if T.size else None


def engine_status(engine: FdiEngine) -> EngineStatus:
    """A snapshot of the state the diagnostics show (`outputs/reporting.py`)."""
    last = engine.events[-1] if engine.events else None
    noise, gate, red = engine.noise, engine.gate, engine.redundancy
    cal = engine.compensation.calibration
    ids = engine.sensor_ids
    rate_from = engine.sets.rate_from
    withhold = engine.detected and engine.config.isolation.withhold_rate_on_detection
    return EngineStatus(
        sensor_ids=ids,
        states=red.states,
        sensor_statistics=tuple(sensor_statistics(engine.tested, engine.n,
                                                  engine.config.detection.detector == "glt")),
        exclusions={s: (sample, reason) for sample, sensors, reason in red.exclusion_log
                    for s in sensors},
        excluded_ids=tuple(engine.excluded_ids),
        mode=red.mode,
        detected=engine.detected,
        withholding=withhold and not rate_from,
        rate_from=tuple(ids[i] for i in rate_from) if engine.detected else (),
        sample=engine.sample,
        last_event=last,
        compensation=CompensationState(
            enabled=engine.filter is not None, calibrating=cal.calibrating,
            calibrated_at=cal.calibrated_at, uncertainty=engine.compensation.uncertainty,
            mdf_widening=engine.mdf_widening, widened=engine.widened),
        noise=NoiseState(engine.sigma, noise.measured,
                         noise.text() if noise.mismatch else ""),
        detection=detection(engine),
        inputs=InputCounts(
            never_reported=tuple(gate.never_reported), rejected=dict(engine.rejected),
            missing=dict(gate.missing), nonphysical=dict(gate.nonphysical), gaps=gate.gaps,
            time_restarts=len(gate.restarts), lost=gate.lost, loss_share=gate.loss_share),
        grouped=engine.config.group_index is not None,
    )


def engine_summary(engine: FdiEngine) -> dict[str, Any]:
    """The run's summary: events, exclusions, rejections, calibration, noise."""
    cal, gate = engine.compensation.calibration, engine.gate
    return {
        "sensor_ids": list(engine.sensor_ids),
        "samples": engine.sample + 1,
        "events": [e.to_json() for e in engine.events],
        "excluded": engine.excluded_ids,
        "mode": engine.mode,
        "rejected": dict(sorted(engine.rejected.items())),
        "compensation": engine.filter is not None,
        "calibrating": cal.calibrating,
        "calibrated": None if cal.calibrated_at is None else {
            "stamp": cal.calibrated_at[0] / 1e9, "sample": cal.calibrated_at[1]},
        "non_physical": dict(sorted(gate.nonphysical.items())),
        "noise_stddev": engine.sigma,
        "measured_noise_stddev": engine.noise.measured,
        "noise_warning": engine.noise.warning,
        **({"time_restarts": len(gate.restarts)} if gate.restarts else {}),
        **({"lost_messages": gate.lost} if gate.lost else {}),
    }


def isolation_price(engine: FdiEngine) -> str:
    """What the consistent-sets rule costs this array in isolation delay (its worst
    separation of a sensor from the span of a pair, `isolability.pair_separation`), for the
    start-up log; '' where pairs are not in scope."""
    red = engine.redundancy
    if not engine.flags.sets or red.mode != "double_isolation":
        return ""
    sep = pair_separation(potter(engine.geometry.H[red.active_list]))
    return separation_text([engine.sensor_ids[i] for i in red.active], sep) if sep else ""


def restart_text(engine: FdiEngine) -> str:
    """What the last restart of the time base was, for a WARN ('' before any)."""
    restarts = engine.gate.restarts
    if not restarts:
        return ""
    before, after = restarts[-1]
    return (f"the clock went back {(before - after) / 1e9:.6g} s (stamp {before / 1e9:.6f} "
            f"s, then {after / 1e9:.6f} s, confirmed by the epochs that followed): a new time "
            "base; the test windows and the filter's time restart, exclusions stay "
            f"({len(restarts)} restart(s) so far)")
