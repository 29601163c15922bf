"""``heightcast export-usd INPUT --out terrain.usdz``: the thin CLI over ``usdexport.terrain.export_usd``."""
from __future__ import annotations

import json

from ingest.cli_options import finite_float, integer


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export-usd",
        help="export a terrain as a USD stage (.usdz, .usda or .usdc)",
        description="Export a tile set or any file ingest reads as a decimated, textured USD mesh "
                    "(east/north/up metres around the dataset's centre, Z up, metres).")
    p.add_argument("input", metavar="INPUT", help="a tile set folder or a DEM / GeoTIFF / heightmap file")
    p.add_argument("--out", required=True, help="output path; the suffix picks .usdz, .usda or .usdc")
    p.add_argument("--max-vertices", type=integer(minimum=3, what="vertices"), default=None,
                   help="vertex budget (default 100000 when --max-error is not given)")
    p.add_argument("--max-error", type=finite_float(minimum=0.0), default=None, metavar="METRES",
                   help="largest vertical error allowed, metres")
    p.add_argument("--exaggeration", type=finite_float(minimum=0.0, above=True), default=1.0, help="vertical exaggeration")
    p.add_argument("--zoom", type=int, default=None, help="tile set zoom to export (default: the finest whose mosaic has at most 4M posts)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    # Here, not at import: every ``heightcast`` command builds this parser, and usd-core (pxr)
    # takes ~0.2 s to import; only export-usd needs it.
    from .terrain import export_usd

    report = export_usd(args.input, args.out, max_vertices=args.max_vertices, max_error=args.max_error,
                        exaggeration=args.exaggeration, zoom=args.zoom)
    if args.json:
        print(json.dumps(report.to_json(), indent=1))
    else:
        print(f"{report.path}: {report.vertices} vertices, {report.triangles} triangles, "
              f"max vertical error {report.max_error_m:.3f} m, {report.seconds:.2f} s")
    return 0
