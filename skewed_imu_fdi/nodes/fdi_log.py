"""fdi_node's log of its epochs: one line per event and per change of redundancy mode, a
line when the clock went back, the noise warning once; rejected epochs and epochs with
silent sensors the first of each kind at once, then one a second."""

from __future__ import annotations

from typing import Any

from ..core.engine import FdiEngine
from ..core.engine_report import restart_text
from ..core.reconfiguration import mode_text
from ..core.results import StepResult
from ..outputs.reporting import event_text


class EpochLog:
    """What of each epoch goes to the node's log (`logger`, rclpy's), and what has gone."""

    def __init__(self, logger: Any, engine: FdiEngine) -> None:
        self._log = logger
        self._engine = engine
        #: the redundancy mode last said
        self.mode = engine.mode
        self._kinds: set[str] = set()  # the kinds of rejection and silence said once
        self._noise_warned = False
        self._restarts = 0

    def report(self, res: StepResult) -> None:
        """Log what `res`, the engine's last epoch, calls for."""
        log, engine = self._log, self._engine
        for ev in res.events:
            log.warning(f"event: {event_text(ev)}")
        if engine.time_restarts != self._restarts:
            self._restarts = engine.time_restarts
            log.warning(restart_text(engine))
        if engine.noise.warning and not self._noise_warned:
            self._noise_warned = True  # once: the summary diagnostic keeps saying it
            log.warning(engine.noise.warning)
        if res.mode != self.mode:
            grouped = engine.config.group_index is not None
            log.warning(
                f"redundancy mode: {self.mode} -> {res.mode} "
                f"({mode_text(res.mode, grouped)}); excluded: "
                f"{', '.join(engine.excluded_ids) or 'none'}"
            )
            self.mode = res.mode
        if not res.accepted:
            count = sum(engine.rejected.values())
            text = f"rejected epoch at {res.stamp_ns * 1e-9:.6f} s: {res.reason} ({count} so far)"
            new_kinds = engine.rejected.keys() - self._kinds
            if new_kinds:
                self._kinds |= new_kinds
                log.warning(text)
            else:
                log.warning(text, throttle_duration_sec=1.0)
        elif res.reason:  # accepted without some sensors (missing, NaN or inf readings)
            text = f"epoch at {res.stamp_ns * 1e-9:.6f} s: {res.reason}"
            silent = {f"silent {k}" for k in engine.missing}
            if silent - self._kinds:
                self._kinds |= silent
                log.warning(text)
            else:
                log.warning(text, throttle_duration_sec=1.0)
