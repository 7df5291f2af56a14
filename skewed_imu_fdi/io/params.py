"""ROS 2 parameter files (YAML) read as ROS reads them: the only YAML the FDI's settings
come from, shared by the command-line tools and the tests (the nodes get theirs from rclpy)."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from ..core.config import ConfigError

__all__ = ["load_parameter_file"]


class _ParamLoader(yaml.SafeLoader):
    """YAML as ROS reads parameter files: '1e-5' is a number (PyYAML's YAML 1.1 wants '1.0e-5')."""


_ParamLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load_parameter_file(path: str | Path, node_names: Sequence[str] = ()) -> dict[str, Any]:
    """Read a ROS 2 parameter file; merge ``/**`` then each of `node_names` (later wins)."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read parameter file {p}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"parameter file {p} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    try:
        doc = yaml.load(text, Loader=_ParamLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        raise ConfigError(f"parameter file {p} is not valid YAML: {exc}".splitlines()[0]) from None
    if not isinstance(doc, dict):
        raise ConfigError(f"parameter file {p} must map node names to 'ros__parameters'")
    merged: dict[str, Any] = {}
    found = False
    wanted = ["/**", *node_names, *(f"/{n}" for n in node_names)]
    keys = [k for k in wanted if k in doc]
    if not keys and len(doc) == 1:
        keys = list(doc)
    for key in keys:
        entry = doc[key]
        if not isinstance(entry, dict) or not isinstance(entry.get("ros__parameters"), dict):
            raise ConfigError(f"parameter file {p}: '{key}' has no 'ros__parameters' mapping")
        merged.update(_flatten(entry["ros__parameters"]))
        found = True
    if not found:
        raise ConfigError(
            f"parameter file {p} has no section for {', '.join(wanted)} "
            f"(sections: {', '.join(map(str, doc))})"
        )
    return merged


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """ROS nested parameter namespaces become dotted names."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out
