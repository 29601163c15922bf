"""The one console script: every subcommand the issues ask for exists and answers --help."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import require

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


@pytest.mark.parametrize("blocked, module", [("tqdm", "ingest.cli"), ("server.headless.inputs", "server.headless.cli")])
def test_a_subcommand_module_that_cannot_import_fails_loudly(blocked, module):
    """A broken install (here a dependency blocked the documented way, ``sys.modules[name] = None``)
    is one line naming the subcommand module and the import error, and exit status 2 — not a
    quietly missing command."""
    code = ("import sys; sys.modules[sys.argv[1]] = None; from server.cli import main; "
            "sys.exit(main(['--help']))")
    result = subprocess.run([sys.executable, "-c", code, blocked], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"heightcast: cannot import the subcommand module {module} (")
    assert f"ModuleNotFoundError: import of {blocked} halted" in lines[0]
