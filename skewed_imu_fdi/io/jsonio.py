"""JSON results (the events JSON of the contract, truth records, reports), written atomically."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from ..core.config import ConfigError

__all__ = ["check_writable", "write_json"]


def write_json(path: Path, summary: dict[str, Any]) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(summary, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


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
