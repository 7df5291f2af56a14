"""fdi_node's input, apart from the engine: the decoding of each imu_array/rates message,
and what the node knows of the stream by wall time (the stale sensors, the input's
problem when none comes or none is taken)."""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ..core.input_gate import FrameCheck
from ..io.bags import JointStateDecoder

_NONE: frozenset[int] = frozenset()


class RatesDecoder:
    """(stamp ns, names, velocities) of a JointState's CDR bytes: bagio's decoder (the one
    replay reads bags with), else rclpy's for whatever it does not handle; with the
    warnings for a frame other than the one expected and for position/effort values."""

    def __init__(self, expected_frame: str) -> None:
        self._decoder = JointStateDecoder()
        self._frames = FrameCheck(expected_frame)

    def __call__(self, data: bytes) -> tuple[tuple[int, Any, Any], list[str]]:
        """The message's content and the warnings it calls for (each said once)."""
        fast = self._decoder(data)
        if fast is not None:
            frame, extra = fast[1], self._decoder.extra
            out = fast[0], fast[2], fast[3]
        else:
            msg = deserialize_message(data, JointState)
            stamp = msg.header.stamp
            frame, extra = msg.header.frame_id, (len(msg.position), len(msg.effort))
            out = stamp.sec * 1_000_000_000 + stamp.nanosec, msg.name, msg.velocity
        if frame == self._frames.expected and extra == (0, 0):
            return out, []
        texts = (self._frames.frame(frame), self._frames.extra(*extra))
        return out, [t for t in texts if t]


class InputWatch:
    """The input by wall time (time.monotonic, s): the messages received and those the
    middleware lost, the last message and the last epoch taken, the last refusal's
    reason, and when each sensor last gave a finite reading.

    Attributes
    ----------
    topic : str
        The input topic, for the problems' text.
    stale_timeout : float
        s without a finite reading after which a sensor is stale (a parameter).
    received, middleware_lost : int
        Messages received; messages the middleware reports lost before they arrived.
    started, last_msg, last_accepted : float
        Wall times of the (re)start, the last message (None: none yet) and the last epoch
        taken.
    refusal : str
        The last refused epoch's reason.
    last_seen : ndarray
        Per sensor, the wall time of its last finite reading.
    """

    def __init__(self, n: int, topic: str, stale_timeout: float, now: float) -> None:
        self.topic = topic
        self.stale_timeout = stale_timeout
        self.received = 0
        self.middleware_lost = 0
        self.started = now
        self.last_msg: float | None = None
        self.last_accepted = now
        self.refusal = ""
        self.last_seen = np.full(n, now)  # a sensor never seen is stale too

    def start(self, now: float) -> None:
        """Taking input starts (again): staleness counts from now."""
        self.started = now
        self.last_msg = None
        self.last_seen[:] = now

    def message(self, now: float, readings: np.ndarray | None) -> None:
        """A message came; `readings` its sensors' values (None: it could not be read)."""
        self.received += 1
        self.last_msg = now
        if readings is not None:
            self.last_seen[np.isfinite(readings)] = now

    def result(self, accepted: bool, reason: str, now: float) -> None:
        """The engine took the epoch (or refused it, for `reason`)."""
        if accepted:
            self.last_accepted = now
        else:
            self.refusal = reason

    def readmitted(self, indices: list[int], now: float) -> None:
        """Sensors back in the set: their staleness counts from now."""
        self.last_seen[indices] = now

    def stale(self, now: float) -> frozenset[int]:
        """Sensors without a finite reading for longer than stale_timeout."""
        if now - self.last_seen.min() <= self.stale_timeout:
            return _NONE  # the usual case, checked without building a set
        old = np.flatnonzero(now - self.last_seen > self.stale_timeout)
        return frozenset(int(i) for i in old)

    def stale_or_all(self, now: float) -> frozenset[int]:
        """The stale sensors; every sensor before the first message."""
        if self.last_msg is None:
            return frozenset(range(self.last_seen.size))
        return self.stale(now)

    def no_input_yet(self) -> str:
        return f"no input yet on {self.topic}"

    def problem(self, now: float) -> str:
        """Why no rate goes out, if none does: no input yet, none for stale_timeout, or
        messages that come and are all refused ('' when epochs are taken)."""
        if self.last_msg is None:
            return self.no_input_yet()
        since = now - self.last_msg
        if since > self.stale_timeout:
            return f"no input for {since:.1f} s on {self.topic}"
        refused = now - max(self.last_accepted, self.started)
        if refused > self.stale_timeout:
            # messages come, none is taken: no rate goes out, whatever the states say
            return (f"no epoch taken for {refused:.1f} s, no rate: every input refused "
                    f"({self.refusal})")
        return ""
