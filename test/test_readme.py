"""The README documents every parameter the FDI takes, with its default."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from skewed_imu_fdi.core.config import FDI_PARAMETERS, SHARED_PARAMETERS

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
#: the section with the FDI's parameter tables (others document other nodes' parameters,
#: some of the same name)
PARAMETERS = README.split("\n## Parameters\n", 1)[1].split("\n## ", 1)[0]


@pytest.mark.parametrize("spec", SHARED_PARAMETERS + FDI_PARAMETERS, ids=lambda s: s.name)
def test_every_parameter_is_in_the_readme_with_its_default(spec) -> None:
    row = re.search(rf"^\| `{re.escape(spec.name)}` \| ([^|]+) \| ([^|]+) \|", PARAMETERS,
                    re.M)
    assert row, f"{spec.name} is not in a README parameter table"
    assert row.group(1).strip() == spec.type
    shown = row.group(2).strip().strip("`")
    if spec.default is None:
        assert shown == "(required)"
    elif spec.type in ("double", "integer"):
        assert float(shown) == spec.default, (spec.name, shown)
    elif spec.type == "bool":
        assert shown == str(spec.default).lower(), (spec.name, shown)
    elif isinstance(spec.default, list):
        assert json.loads(shown) == spec.default, (spec.name, shown)
    else:  # (an empty string shows as '')
        assert shown == spec.default or (spec.default == "" and shown == "''"), \
            (spec.name, shown)


def test_the_readme_opens_with_the_two_commands() -> None:
    lines = [line.strip() for line in README.splitlines() if line.strip()]
    assert lines[1:3] == ["./run demo", "./run test"]
