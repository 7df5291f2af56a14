"""`python -m skewed_imu_fdi.cli.foxglove_layout PARAMS_FILE [--namespace NS]
[--node-name NAME] [--out FILE]`: the Foxglove layout (`outputs.foxglove.layout`) of the
array a parameter file describes (README, 'Foxglove')."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..core.config import ConfigError
from ..outputs.foxglove import layout
from .replay import fdi_config_from_file

PROG = "foxglove"


def main(argv: list[str] | None = None) -> int:
    """Write the Foxglove layout of the array a parameter file describes."""
    ap = argparse.ArgumentParser(prog=PROG, description=(main.__doc__ or "").split("\n")[0])
    ap.add_argument("params_file", type=Path, help="the FDI's parameter file")
    ap.add_argument("--namespace", default="", help="the namespace fdi_node runs in (none)")
    ap.add_argument("--node-name", default="fdi_node",
                    help="the section of the parameter file, and the node's name (fdi_node)")
    ap.add_argument("--out", type=Path, default=None, help="the layout file (default: stdout)")
    args = ap.parse_args(argv)
    try:
        config = fdi_config_from_file(args.params_file, args.node_name)
        text = json.dumps(layout(config, args.namespace, args.node_name), indent=2) + "\n"
        if args.out is None:
            sys.stdout.write(text)
        else:
            args.out.write_text(text)
    except (ConfigError, OSError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
