"""The one console script: every subcommand the issues ask for exists and answers --help."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import require

SUBCOMMANDS = ["ingest", "info", "serve", "render", "export-usd"]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, timeout=120)


def test_top_level_help_lists_every_subcommand():
    result = run_cli("--help")
    assert result.returncode == 0, result.stderr
    for name in SUBCOMMANDS:
        assert name in result.stdout, f"'heightcast --help' does not list {name!r}:\n{result.stdout}"


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_subcommand_help_exits_zero(name):
    result = run_cli(name, "--help")
    assert result.returncode == 0, f"heightcast {name} --help failed:\n{result.stderr}"
    assert "usage: heightcast " + name in result.stdout


def test_installed_console_script_runs():
    """The `heightcast` entry point that pip installed (not only `python -m server.cli`)."""
    script = Path(sys.executable).with_name("heightcast")
    found = str(script) if script.exists() else shutil.which("heightcast")
    require(found is not None, "the heightcast console script is not installed (pip install -e .)")
    result = subprocess.run([found, "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert all(name in result.stdout for name in SUBCOMMANDS)
