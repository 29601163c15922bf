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


def pytest_collection_modifyitems(config, items):
    """Tests in a module that starts the real server (it imports ``server_harness.ServerProcess``:
    uvicorn in a subprocess, a second or more each) are ``slow``, so ``make check`` leaves them out."""
    for item in items:
        if getattr(getattr(item, "module", None), "ServerProcess", None) is not None:
            item.add_marker(pytest.mark.slow)
