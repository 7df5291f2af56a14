"""The golden set's comparison: what replay wrote for a case, reduced to what must stay
exact and the floats that may move by rounding, and the two compared with the stated
tolerances.

Exact: the events JSON's every non-float value, every topic's message count and log
times, fdi/imu's headers and its fields the FDI does not provide, and each diagnostic
message with its floats masked (stamps, names, levels, hardware ids, keys, texts, every
integer). Within tolerance: rates and covariances within RATE_RTOL of the largest element
(per message, on a sample of messages, and their sums over every message), test
statistics and thresholds within STAT_ATOL (χ² units), every other float within
VALUE_RTOL; a number a diagnostic prints also within one unit of its last printed digit.
A statistic within STAT_ATOL of its threshold, in any message, is reported
(`near_thresholds`): there the decision itself is rounding.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader

from skewed_imu_fdi.io.bags import TYPESTORE

RATE_RTOL = 1e-9
STAT_ATOL = 1e-5
VALUE_RTOL = 1e-7
#: messages of each topic whose floats are kept (evenly spaced, the last one included)
SAMPLES = 48
#: the doubles a sensor_msgs/Imu ends with (orientation and its covariance, the rate and
#: its covariance, linear acceleration and its covariance); the rate and its covariance
IMU_DOUBLES = 37
RATE_COLUMNS = slice(13, 25)
#: a float as the outputs format one: with a point or an exponent (integers are exact)
FLOAT = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d*|\.\d+|\d+(?=[eE]))(?:[eE][-+]?\d+)?(?![\w.])"
                   r"|(?<![\w.])[-+]?(?:inf|nan)(?![\w.])")


def _sha(h: Any) -> str:
    return h.hexdigest()


def _is_statistic(key: str, status: str) -> bool:
    return "statistic" in key or "threshold" in key or status.endswith(": glt dfi")


#: (statistic, threshold) keys of a status whose decision compares the two
PAIRS = (("statistic", "threshold"), ("glr statistic", "glr threshold"))


def _diagnostic(msg: Any) -> tuple[bytes, list[str], str, float]:
    """(its exact part as bytes, its floats in order as printed, each float's kind:
    s statistic, v other; the smallest distance of a statistic from its threshold, inf if
    none)."""
    exact: list[Any] = [msg.header.stamp.sec, msg.header.stamp.nanosec]
    floats: list[str] = []
    kinds: list[str] = []
    margin = math.inf

    def take(text: str, kind: str) -> str:
        found = [m.group(0) for m in FLOAT.finditer(text)]
        floats.extend(found)
        kinds.extend(kind * len(found))
        return FLOAT.sub("#", text)

    for st in msg.status:
        exact += [st.name, int.from_bytes(st.level, "little") if isinstance(st.level, bytes)
                  else int(st.level), st.hardware_id, take(st.message, "v")]
        for kv in st.values:
            exact += [kv.key, take(kv.value, "s" if _is_statistic(kv.key, st.name) else "v")]
        values = {kv.key: kv.value for kv in st.values}
        for stat, threshold in PAIRS:
            with contextlib.suppress(KeyError, ValueError):
                margin = min(margin, abs(float(values[stat]) - float(values[threshold])))
    return json.dumps(exact).encode(), floats, "".join(kinds), margin


def _sampled(count: int) -> list[int]:
    if count <= SAMPLES:
        return list(range(count))
    return sorted({round(i * (count - 1) / (SAMPLES - 1)) for i in range(SAMPLES)})


def _events(value: Any) -> tuple[Any, list[float]]:
    """The events JSON with its floats replaced by '#', and the floats in order."""
    floats: list[float] = []

    def walk(v: Any) -> Any:
        if isinstance(v, float):
            floats.append(v)
            return "#"
        if isinstance(v, dict):
            return {k: walk(x) for k, x in v.items()}
        if isinstance(v, list):
            return [walk(x) for x in v]
        return v

    return walk(value), floats


def fingerprint(bag: Path, events_text: str) -> dict[str, Any]:
    """What of a replay's output bag and events JSON the golden set keeps."""
    events, event_floats = _events(json.loads(events_text))
    by_topic: dict[str, list[tuple[int, bytes, str]]] = {}
    with Reader(bag) as r:
        meta = [r.start_time, r.end_time, r.duration, r.message_count]
        for conn, t, raw in r.messages():
            by_topic.setdefault(conn.topic, []).append((t, bytes(raw), conn.msgtype))
    topics: dict[str, Any] = {}
    for topic, msgs in sorted(by_topic.items()):
        times = hashlib.sha256(np.array([t for t, _, _ in msgs], dtype="<i8").tobytes())
        entry: dict[str, Any] = {"messages": len(msgs), "log_times": _sha(times)}
        keep = _sampled(len(msgs))
        if msgs[0][2] == "sensor_msgs/msg/Imu":
            body = 8 * IMU_DOUBLES
            head = hashlib.sha256()
            values = np.frombuffer(b"".join(raw[-body:] for _, raw, _ in msgs),
                                   dtype="<f8").reshape(-1, IMU_DOUBLES)
            for _, raw, _ in msgs:
                head.update(raw[:-body])
            fixed = np.concatenate([values[:, :RATE_COLUMNS.start],
                                    values[:, RATE_COLUMNS.stop:]], axis=1)
            head.update(fixed.tobytes())
            rc = values[:, RATE_COLUMNS]
            entry.update(exact=_sha(head), sampled=keep, values=rc[keep].tolist(),
                         sums=rc.sum(axis=0).tolist(), scale=float(np.max(np.abs(rc),
                                                                          initial=0.0)))
        else:
            exact = hashlib.sha256()
            sampled: list[list[str]] = []
            kinds: list[str] = []
            closest = (math.inf, -1)
            chosen = set(keep)
            for i, (_, raw, ty) in enumerate(msgs):
                part, floats, kind, margin = _diagnostic(TYPESTORE.deserialize_cdr(raw, ty))
                exact.update(len(part).to_bytes(4, "little") + part)
                closest = min(closest, (margin, i))
                if i in chosen:
                    sampled.append(floats)
                    kinds.append(kind)
            entry.update(exact=_sha(exact), sampled=keep, values=sampled, kinds=kinds)
            if closest[1] >= 0 and math.isfinite(closest[0]):
                entry["closest_to_threshold"] = {"margin": closest[0], "message": closest[1]}
        topics[topic] = entry
    return {"events": events, "event_floats": event_floats, "metadata": meta,
            "topics": topics}


def _resolution(text: str) -> float:
    """One unit in the last digit of a number as printed ('7.60657': 1e-5)."""
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (int(exponent or 0) - decimals)


def _close(a: float | str, b: float | str, kind: str) -> bool:
    """Within the tolerance of its kind, or (a number as printed) within one unit of its
    last digit: a diagnostic prints 6 or 9 significant digits, and rounding may flip the
    last."""
    x, y = float(a), float(b)
    if math.isnan(x) or math.isnan(y):
        return math.isnan(x) and math.isnan(y)
    if x == y:
        return True
    if isinstance(a, str) and isinstance(b, str) and \
            abs(x - y) <= 1.000001 * max(_resolution(a), _resolution(b)):
        return True
    if kind == "s":
        return abs(x - y) <= STAT_ATOL
    return math.isclose(x, y, rel_tol=VALUE_RTOL, abs_tol=1e-300)


def differences(got: dict[str, Any], want: dict[str, Any]) -> list[str]:
    """What differs beyond the tolerances (empty: the same)."""
    out: list[str] = []
    if got["events"] != want["events"]:
        out.append("events: a non-float value differs")
    if len(got["event_floats"]) != len(want["event_floats"]) or not all(
            _close(a, b, "v") for a, b in zip(got["event_floats"], want["event_floats"],
                                              strict=True)):
        out.append("events: a float beyond tolerance")
    if got["metadata"] != want["metadata"]:
        out.append(f"bag metadata {got['metadata']} != {want['metadata']}")
    if sorted(got["topics"]) != sorted(want["topics"]):
        return out + [f"topics {sorted(got['topics'])} != {sorted(want['topics'])}"]
    for topic, w in want["topics"].items():
        g = got["topics"][topic]
        for key in ("messages", "log_times", "exact", "sampled"):
            if g[key] != w[key]:
                out.append(f"{topic}: {key} differs")
        if out:
            continue
        if "sums" in w:
            a, b = np.asarray(g["values"]), np.asarray(w["values"])
            err = np.max(np.abs(a - b), axis=1, initial=0.0)
            bad = np.flatnonzero(err > RATE_RTOL * np.max(np.abs(b), axis=1, initial=0.0))
            if bad.size:
                out.append(f"{topic}: sampled message {w['sampled'][bad[0]]} beyond "
                           f"{RATE_RTOL:g} of its largest element")
            if not np.allclose(g["sums"], w["sums"], rtol=0.0,
                               atol=RATE_RTOL * w["scale"] * g["messages"]):
                out.append(f"{topic}: the sums over every message beyond tolerance")
            continue
        for i, (a, b, kind) in enumerate(zip(g["values"], w["values"], w["kinds"],
                                             strict=True)):
            if len(a) != len(b) or not all(_close(x, y, k) for x, y, k in zip(a, b, kind,
                                                                             strict=True)):
                out.append(f"{topic}: sampled message {w['sampled'][i]} beyond tolerance")
                break
    return out


def near_thresholds(fp: dict[str, Any]) -> list[str]:
    """The topics where some statistic, in any message, lies within STAT_ATOL of its
    threshold."""
    out = []
    for topic, entry in fp["topics"].items():
        near = entry.get("closest_to_threshold")
        if near is not None and near["margin"] <= STAT_ATOL:
            out.append(f"{topic} message {near['message']}: a statistic {near['margin']:.3g} "
                       "from its threshold")
    return out
