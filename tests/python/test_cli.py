"""The one console script: every subcommand the issues ask for exists and answers --help."""
from __future__ import annotations

import subprocess
import sys

import pytest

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
