"""The ``heightcast`` console script: one thin argparse front over the library.

Each subcommand lives in its own module and registers itself through ``add_parser(subparsers)``;
bad input (any ``ingest.errors.IngestError``) becomes one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# (module, attribute) pairs; each module exposes add_parser(subparsers) -> None and sets
# ``func`` on its parser. Modules that are not written yet are skipped, so the CLI grows as the
# issues land without this file changing shape.
SUBCOMMAND_MODULES = [
    "ingest.cli",          # ingest, info
    "usdexport.cli",       # export-usd
    "server.serve_cli",    # serve
    "server.headless.cli", # render
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="heightcast", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and (name == exc.name or name.startswith(exc.name + ".")):  # not written yet
                continue
            raise
        module.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ingest.errors import IngestError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except IngestError as exc:
        print(f"heightcast {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
