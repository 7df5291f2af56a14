"""docs/parameters.md is what the parameter tables in the code give."""

from __future__ import annotations

from skewed_imu_fdi.core.config import FDI_PARAMETERS
from skewed_imu_fdi.tools import parameters_doc


def test_the_parameter_page_is_current() -> None:
    assert parameters_doc.main(["--check"]) == 0, \
        "docs/parameters.md is stale: python -m skewed_imu_fdi.tools.parameters_doc"


def test_every_range_and_its_reason_is_on_the_page() -> None:
    page = parameters_doc.OUT.read_text(encoding="utf-8")
    for spec in FDI_PARAMETERS:
        assert f"| `{spec.name}` |" in page
        if spec.why:
            assert spec.why in page, spec.name
