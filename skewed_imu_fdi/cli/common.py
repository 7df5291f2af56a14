"""Helpers shared by the command-line tools: parameter loading and one-line errors."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from ..core.config import ConfigError
from ..io.jsonio import check_writable
from ..io.params import load_parameter_file


def fail(prog: str, message: str, code: int = 1) -> NoReturn:
    """Print one line to stderr and exit non-zero."""
    print(f"{prog}: error: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(code)


def load_params(path: str | Path, node_names: Sequence[str]) -> dict[str, Any]:
    return load_parameter_file(path, node_names)


__all__ = ["ConfigError", "check_writable", "fail", "load_params"]
