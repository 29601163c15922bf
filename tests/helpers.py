"""What every test folder shares: where the repository and the real DEMs are, and ``require``.

Import it as ``from tests.helpers import require`` (pyproject's pytest ``pythonpath = ["."]`` puts
the repository root on ``sys.path``; ``tests`` is a namespace package).

``TEST_DATA`` is the folder of real USGS DEMs: ``$HEIGHTCAST_TEST_DATA``, default
``<repo>/../shared/data/usgsdem``. The node browser tests read the same variable with the same
default in ``tests/browser/harness.mjs`` (one definition per language).
"""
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
