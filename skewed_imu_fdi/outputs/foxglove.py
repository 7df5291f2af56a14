"""A Foxglove layout for an FDI configuration (README, 'Foxglove').

    python -m skewed_imu_fdi.cli.foxglove_layout PARAMS_FILE [--namespace NS] [--out FILE]

writes (`layout`) the layout of the array a parameter file describes: the reconfigured rate
`fdi/imu` against `sim/truth` per axis; the detection statistic against its threshold; each
hypothesis's statistic against its own threshold (the leave-one-out tests in one plot, the
leave-two-out and group tests in another), from `fdi/statistics`; the `/diagnostics`
summary and the array's status; and the fault state's transitions, one row per sensor and
per group. With a namespace, the topics are the namespace's and the statuses' names the
node's fully qualified name, as `fdi_node` publishes them there. The committed
`config/foxglove/skewed_imu_fdi.json` is this module's layout of the dodecahedron.
"""

from __future__ import annotations

from typing import Any

from ..core.engine import FdiConfig, FdiEngine
from .fault_state import FAULT_STATE_TOPIC
from .fdi_outputs import BankText

#: the colours of the three axes (matplotlib's first three), the truth's half transparent
AXIS_COLOURS = ("#1f77b4", "#2ca02c", "#d62728")
THRESHOLD_COLOUR = "#7f7f7f"
PLOT_STYLE = {"showLegend": True, "legendDisplay": "floating", "showXAxisLabels": True,
              "showYAxisLabels": True, "isSynced": True, "xAxisVal": "timestamp"}


def _series(value: str, label: str, colour: str | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"value": value, "enabled": True, "timestampMethod": "headerStamp",
                           "label": label}
    if colour:
        out["color"] = colour
    return out


def _field(topic: str, status: str, key: str) -> str:
    return f'{topic}.status[:]{{name=="{status}"}}.values[:]{{key=="{key}"}}.value'


def layout(config: FdiConfig, namespace: str = "", node: str = "fdi_node") -> dict[str, Any]:
    """The layout (a dict to write as JSON) for `config`'s array, as `node` publishes it
    in `namespace` ('' or '/': the root namespace)."""
    ns = namespace.strip("/")
    topic = (lambda t: f"/{ns}/{t}") if ns else (lambda t: f"/{t}")
    node_name = f"/{ns}/{node}" if ns else node  # nodes.common.status_prefix
    hw_prefix = f"{ns}/" if ns else ""  # nodes.common.hardware_prefix
    bank = FdiEngine(config).bank
    text = BankText(config, node_name, bank, hw_prefix)
    stats = topic("fdi/statistics")
    rate_paths = []
    for axis, colour in zip("xyz", AXIS_COLOURS, strict=True):
        rate_paths += [_series(f"{topic('fdi/imu')}.angular_velocity.{axis}",
                               f"fdi/imu {axis}", colour),
                       _series(f"{topic('sim/truth')}.angular_velocity.{axis}",
                               f"truth {axis}", colour + "80")]
    detection = [i for i, h in enumerate(bank.hypotheses) if not h]
    # a hypothesis that leaves no parity relation is never tested: nothing to plot
    singles = [i for i, h in enumerate(bank.hypotheses) if len(h) == 1 and bank.dof[i] > 0]
    more = [i for i, h in enumerate(bank.hypotheses) if len(h) > 1 and bank.dof[i] > 0]

    def tests(indices: list[int]) -> list[dict[str, Any]]:
        out = []
        for i in indices:
            label = text.names[i].split(": ", 1)[1]
            out.append(_series(_field(stats, text.names[i], "statistic"), label))
            out.append(_series(_field(stats, text.names[i], "threshold"),
                               f"threshold {label}", THRESHOLD_COLOUR))
        return out

    configs: dict[str, Any] = {
        "Plot!rate": {"title": "Reconfigured rate (fdi/imu) against the truth, rad/s",
                      "paths": rate_paths, **PLOT_STYLE},
        "Plot!detection": {
            "title": "Detection: the window statistic against its threshold (chi-square)",
            "paths": [_series(_field(stats, text.names[i], "statistic"),
                              "detection statistic", "#d62728") for i in detection]
            + [_series(_field(stats, text.names[i], "threshold"), "detection threshold",
                       THRESHOLD_COLOUR) for i in detection], **PLOT_STYLE},
        "Plot!isolation": {
            "title": "Isolation: each leave-one-out statistic against its threshold",
            "paths": tests(singles), **PLOT_STYLE},
    }
    if more:
        configs["Plot!isolation_more"] = {
            "title": "Isolation: each leave-two-out (and group) statistic against its "
                     "threshold", "paths": tests(more), **PLOT_STYLE}
    configs["DiagnosticSummary!fdi"] = {"topicToRender": "/diagnostics", "pinnedIds": [],
                                        "hardwareIdFilter": hw_prefix, "sortByLevel": True}
    configs["DiagnosticStatusPanel!array"] = {
        "topicToRender": "/diagnostics", "selectedHardwareId": hw_prefix + config.frame_id,
        "selectedName": f"{node_name}: array", "collapsedSections": []}
    rows = ["array"] + list(config.sensor_ids) + [f"group:{g}" for g in _groups(config)]
    configs["StateTransitions!events"] = {
        "title": "Fault state",
        "paths": [{"value": f'{topic(FAULT_STATE_TOPIC)}.status[:]{{name=="{r}"}}.message',
                   "timestampMethod": "receiveTime"} for r in rows],
        "isSynced": True}
    plots: Any = {"direction": "column", "splitPercentage": 50, "first": "Plot!detection",
                  "second": "Plot!isolation"}
    if more:
        plots = {"direction": "column", "splitPercentage": 33, "first": "Plot!detection",
                 "second": {"direction": "column", "splitPercentage": 50,
                            "first": "Plot!isolation", "second": "Plot!isolation_more"}}
    return {
        "configById": configs,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {
            "direction": "row", "splitPercentage": 62,
            "first": {"direction": "column", "splitPercentage": 34, "first": "Plot!rate",
                      "second": plots},
            "second": {"direction": "column", "splitPercentage": 45,
                       "first": "DiagnosticSummary!fdi",
                       "second": {"direction": "column", "splitPercentage": 55,
                                  "first": "DiagnosticStatusPanel!array",
                                  "second": "StateTransitions!events"}}},
    }


def _groups(config: FdiConfig) -> list[str]:
    """The fault groups, which have a state of their own when sensor_groups is set."""
    return list(dict.fromkeys(config.inputs.sensor_groups))
