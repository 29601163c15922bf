"""Shared test fixtures: where the real DEMs live, and the CI rule that nothing skips silently."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
TEST_DATA = Path(os.environ.get("HEIGHTCAST_TEST_DATA", REPO.parent / "shared" / "data" / "usgsdem"))
ON_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def require(condition: bool, reason: str) -> None:
    """Skip when a system part is missing locally; under CI=true fail with the reason instead."""
    if condition:
        return
    if ON_CI:
        pytest.fail(f"missing system part (CI=true forbids skipping): {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def usgsdem_dir() -> Path:
    """The folder of real USGS DEMs and GDAL's readings (``reference/``)."""
    require(TEST_DATA.is_dir(), f"test data not found at {TEST_DATA} (set HEIGHTCAST_TEST_DATA)")
    return TEST_DATA
