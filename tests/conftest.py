"""Shared test fixtures: where the real DEMs live (``tests.helpers`` has the helpers themselves)."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import TEST_DATA, require


@pytest.fixture(scope="session")
def usgsdem_dir() -> Path:
    """The folder of real USGS DEMs and GDAL's readings (``reference/``)."""
    require(TEST_DATA.is_dir(), f"test data not found at {TEST_DATA} (set HEIGHTCAST_TEST_DATA)")
    return TEST_DATA
