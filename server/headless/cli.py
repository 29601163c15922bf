"""``heightcast render``: one frame of a tile set or elevation file through the headless renderer."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ingest.cli_options import image_size

from .errors import RenderError
from .frame import write_png
from .inputs import MAX_SIDE, default_camera, load_input
from .modes import DEBUG, MODES, SURFACES


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "render", help="render a tile set or elevation file to PNG through EGL (same shaders as the browser)",
        description="Render INPUT (a tile set folder, a .npy array of metres, or any file ingest reads) "
                    "with the web/shaders ray caster through a headless EGL context.")
    p.add_argument("input", type=Path, help="tile set folder, .npy (metres) or DEM / GeoTIFF / heightmap image")
    p.add_argument("--camera", type=Path, help="CAMERA.json (projection, eye, target, up, fovy_deg | ortho_height, "
                                               "light, water, exaggeration); default: oblique view from the south")
    p.add_argument("--mode", choices=list(MODES), default="maxmip")
    p.add_argument("--surface", choices=list(SURFACES), default="bilinear")
    p.add_argument("--size", type=image_size, default=(1280, 720), help="WIDTHxHEIGHT pixels (default 1280x720)")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--dump", type=Path, help="write the per-pixel dump (.npz): origin, direction, hit, t, "
                                             "position, fetches, exhausted, heights, surface, ...")
    p.add_argument("--zoom", type=int, help=f"tile set zoom (default: the finest whose mosaic fits {MAX_SIDE}^2 texels)")
    p.add_argument("--spacing", type=float, help="ground metres per post (default: from the file; 1 for .npy)")
    p.add_argument("--wrap", action="store_true", help="tileable map: wrap around (power-of-two sizes)")
    p.add_argument("--debug", choices=list(DEBUG), default="none")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .render import render   # loads OpenGL: only when a frame is drawn, not for `heightcast --help`

    try:
        camera = json.loads(args.camera.read_text(encoding="utf-8")) if args.camera else None
        if camera is not None and not isinstance(camera, dict):
            raise RenderError(f"{args.camera}: a camera must be a JSON object, got {type(camera).__name__}")
        exaggeration = float((camera or {}).get("exaggeration", 1.0))
        heights, colour, info = load_input(args.input, zoom=args.zoom, exaggeration=exaggeration,
                                           spacing=args.spacing)
        if camera is None:
            camera = default_camera(heights, args.size)
        result = render(heights, colour, camera, mode=args.mode, surface=args.surface, size=args.size,
                        wrap=args.wrap or info.get("wrap", False), debug=args.debug)
        write_png(result.image, args.out)
        if args.dump:
            result.save_dump(args.dump)
    except (RenderError, json.JSONDecodeError) as exc:   # RenderError includes CameraError
        print(f"heightcast render: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"heightcast render: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    n = result.hit.size
    print(f"{args.out}: {args.size[0]}x{args.size[1]} {args.mode}/{args.surface} on {result.gl_renderer}: "
          f"{result.hit.sum() / n:.1%} hit, {result.fetches.mean():.1f} mean fetches/pixel, "
          f"{int(result.exhausted.sum())} exhausted, {result.seconds:.2f} s ({info['kind']})")
    return 0
