"""Helpers shared by the command-line tools: parameter loading and one-line errors."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from ..core.config import ConfigError
from ..io.params import load_parameter_file


def fail(prog: str, message: str, code: int = 1) -> NoReturn:
    """Print one line to stderr and exit non-zero."""
    print(f"{prog}: error: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(code)


def load_params(path: str | Path, node_names: Sequence[str]) -> dict[str, Any]:
    return load_parameter_file(path, node_names)


def check_writable(path: Path, what: str, *, folder: bool = False) -> None:
    """Fail early (ConfigError, one line) when `path` cannot be written, so that a long
    computation or a half-written output does not come before the error.

    A file: its folder must exist or be creatable, be writable, and the path must not be a
    folder. A folder (`folder`): it is created if missing and a probe file written in it."""
    path = Path(path)
    target = path if folder else path.parent
    if not folder and path.is_dir():
        raise ConfigError(f"{what} {path} is a folder, not a file")
    try:
        target.mkdir(parents=True, exist_ok=True)
        probe = target / f".{path.name or 'out'}.write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{what} {path} is not writable: {exc.strerror or exc}") from None


__all__ = ["ConfigError", "check_writable", "fail", "load_params"]
