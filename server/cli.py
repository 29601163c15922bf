"""The ``heightcast`` console script: one thin argparse front over the library.

Each subcommand lives in its own module and registers itself through ``add_parser(subparsers)``;
bad input (any ``ingest.errors.IngestError``) becomes one line on stderr and exit code 2. So does a
broken install: a subcommand module that cannot be imported (a missing dependency, a half-copied
package) is named with its import error, never skipped, so it cannot pass for a missing command.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from ingest.errors import IngestError

# Each module exposes add_parser(subparsers) -> None and sets ``func`` on its parser.
SUBCOMMAND_MODULES = [
    "ingest.cli",          # ingest, info
    "usdexport.cli",       # export-usd
    "server.serve_cli",    # serve
    "server.headless.cli", # render
    "ingest.convert_cli",  # convert (tile set folder <-> PMTiles archives)
]


class BrokenInstall(Exception):
    """A subcommand module that cannot be imported; the message names it and the import error."""


def build_parser() -> argparse.ArgumentParser:
    """The heightcast parser with every subcommand; BrokenInstall when a module cannot be imported."""
    parser = argparse.ArgumentParser(prog="heightcast", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError as exc:
            raise BrokenInstall(f"cannot import the subcommand module {name} "
                                f"({type(exc).__name__}: {exc}); is the install complete?") from None
        module.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
    except BrokenInstall as exc:
        print(f"heightcast: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except IngestError as exc:
        print(f"heightcast {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
