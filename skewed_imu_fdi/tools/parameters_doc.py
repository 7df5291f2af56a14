"""parameters_doc: docs/parameters.md, generated from the parameter tables in the code.

    python -m skewed_imu_fdi.tools.parameters_doc [--out docs/parameters.md] [--check]

One table per node (and replay, which reads the FDI's): name, type, default, the range a
value must lie in and why, whether it can change at run time, and what it means. With
--check, exit 1 when the file differs from what the tables give (test_parameters_doc runs
it). Nothing in the page is written by hand.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from ..core.config import FDI_PARAMETERS, SHARED_PARAMETERS, ParamSpec, first_paragraph
from ..nodes.specs import FDI_NODE_PARAMETERS, IMU_ARRAY_PARAMETERS, SIMULATOR_NODE_PARAMETERS
from ..sim.scenario import SCENARIO_PARAMETERS

PROG = "parameters_doc"
OUT = Path(__file__).resolve().parents[2] / "docs" / "parameters.md"

TABLES: tuple[tuple[str, str, Sequence[ParamSpec]], ...] = (
    ("Shared", "simulator_node, fdi_node, fdi_lifecycle_node, replay, simulate",
     SHARED_PARAMETERS),
    ("The FDI's", "fdi_node, fdi_lifecycle_node, replay", FDI_PARAMETERS),
    ("fdi_node's own", "fdi_node, fdi_lifecycle_node", FDI_NODE_PARAMETERS),
    ("The scenario", "simulator_node, simulate", SCENARIO_PARAMETERS),
    ("simulator_node's own", "simulator_node", SIMULATOR_NODE_PARAMETERS),
    ("imu_array_adapter", "imu_array_adapter, replay (a bag of IMU topics)", IMU_ARRAY_PARAMETERS),
)


def _default(spec: ParamSpec) -> str:
    if spec.default is None:
        return "required"
    if isinstance(spec.default, bool):
        return f"`{str(spec.default).lower()}`"
    if isinstance(spec.default, str):
        return f"`{spec.default}`" if spec.default else '`""`'
    return f"`{spec.default!r}`"


def _range(spec: ParamSpec) -> str:
    if spec.choices:
        return "one of " + ", ".join(f"`{c}`" for c in spec.choices)
    lo, hi = spec.minimum, spec.maximum
    if lo is None and hi is None:
        return "—"
    low = "" if lo is None else (f"> {lo:g}" if spec.exclusive_minimum else f"≥ {lo:g}")
    high = "" if hi is None else f"≤ {hi:g}"
    text = ", ".join(x for x in (low, high) if x)
    return f"{text} ({spec.why})" if spec.why else text


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render() -> str:
    lines = ["# Parameters", "",
             "Generated from the parameter tables in the code by "
             "`python -m skewed_imu_fdi.tools.parameters_doc` (a test fails when this page is "
             "stale). Every value is checked against its type and range at start-up and, for "
             "the ones that can change at run time, at every `ros2 param set`; a refusal says "
             "which bound and why. Parameter files are the usual ROS 2 ones "
             "(`NODE_NAME: ros__parameters:` or `/**: ros__parameters:`); an on/off choice "
             "may be written as YAML writes booleans (`on`, `true`, `yes`, quoted or not).",
             ""]
    for title, who, specs in TABLES:
        lines += [f"## {title}", "", f"Read by: {who}.", "",
                  "| name | type | default | range | run time | meaning |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for s in specs:
            lines.append(f"| `{s.name}` | {s.type} | {_cell(_default(s))} | "
                         f"{_cell(_range(s))} | {'settable' if not s.read_only else 'fixed'} "
                         f"| {_cell(s.description)} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--check", action="store_true", help="exit 1 when the file is stale")
    args = ap.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.is_file() else ""
        if current != text:
            print(f"{PROG}: {args.out} is stale: run python -m skewed_imu_fdi.tools."
                  f"{PROG}", file=sys.stderr)
            return 1
        return 0
    args.out.write_text(text, encoding="utf-8")
    print(f"{PROG}: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
