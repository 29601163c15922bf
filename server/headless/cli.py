"""``heightcast render``: one frame of a tile set or elevation file through the headless renderer.

One program, two ways to choose the pages (issue 13 item 5, "one path"). INPUT flattened at one
zoom (a file, or a tile set without ``--view``; ``--camera`` in its texel frame) is drawn as a
one-level cut of 256^2 pages (``render.render``, ``array_cut``: bilinear samples at texel centres,
half a texel east and north of the retired single texture's). A tile set given ``--view`` or
``--budget-mb`` takes the streaming path (issue 13,
docs/streaming.md): ``stream.select`` names the drawn cut of the view inside the budget (the
viewer's residency rule, converged, so a view always gives the same cut), then
``stream_render`` draws that cut with the Selection's camera (the streaming frame: max-zoom
texels). ``--json`` prints the summary (``resident_bytes``: GPU bytes of the resident pages,
heights + max chain + colour, never above the budget); ``--dump`` adds the per-pixel ``zoom``
(-1 on a miss).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ingest.cli_options import image_size

from .errors import RenderError
from .frame import write_png
from .inputs import MAX_SIDE, default_camera, load_input
from .modes import DEBUG, MODES, SURFACES
from .sun import parse_instant, sun_direction, sun_position


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "render", help="render a tile set or elevation file to PNG through EGL (same shaders as the browser)",
        description="Render INPUT (a tile set folder, a .npy array of metres, or any file ingest reads) "
                    "with the web/shaders ray caster through a headless EGL context.")
    p.add_argument("input", type=Path, help="tile set folder, .npy (metres) or DEM / GeoTIFF / heightmap image")
    p.add_argument("--camera", type=Path, help="CAMERA.json (projection, eye, target, up, fovy_deg | ortho_height, "
                                               "light, water, exaggeration); default: oblique view from the south; "
                                               "with --view only its light and water (frame units: max-zoom texels)")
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
    p.add_argument("--atmosphere", choices=["on", "off"],
                   help="aerial perspective and the sun in the sky (default: the camera's \"atmosphere\", else on; never in a debug view)")
    p.add_argument("--samples", type=int, default=1, metavar="N",
                   help="anti-aliasing: the mean of N draws at sub-pixel offsets (R2; the dump is the centre sample's; default 1)")
    p.add_argument("--sun-time", type=_instant, metavar="ISO8601",
                   help="light by the sun at this instant (e.g. 2026-06-21T17:30:00Z or ...-05:00; no offset = UTC), "
                        "seen from the tile set's centre (NOAA's solar position; overrides the camera's sun direction)")
    p.add_argument("--sun-at", type=_lonlat, metavar="LON,LAT",
                   help="where --sun-time's sun is seen from, degrees (default: the tile set's centre; needed for files; "
                        "write --sun-at=... when LON is negative)")
    s = p.add_argument_group("streaming (a tile set at native resolution; docs/streaming.md)")
    s.add_argument("--view", help="the viewer's URL-hash v= value LON,LAT,H,DIST,AZ,EL,FOV (degrees, metres); "
                                  "renders the tile set through the streamed quadtree (write --view=... when LON is negative)")
    s.add_argument("--ortho", action="store_true", help="orthographic, as the viewer's p=o (with --view)")
    s.add_argument("--budget-mb", type=float, help="GPU budget in MiB for the resident pages (default 192)")
    s.add_argument("--sse", type=float, help="screen-space error: pixels a texel may cover (default 1)")
    s.add_argument("--imagery", choices=["on", "off"],
                   help="with --view: colour tiles finer than the heights stream on their own LOD (on, the "
                   "default) or stop at the heights' max zoom (off, as the viewer's ?imagery=0)")
    s.add_argument("--json", action="store_true", help="print the streaming summary as JSON (resident_bytes, ...)")
    p.set_defaults(func=run)


def _instant(text: str):
    try:
        return parse_instant(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _lonlat(text: str) -> tuple[float, float]:
    try:
        lon, lat = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not LON,LAT degrees: {text!r}") from None
    if not (abs(lon) <= 180 and abs(lat) <= 90):
        raise argparse.ArgumentTypeError(f"LON,LAT must be within +-180, +-90 degrees, got {text!r}")
    return lon, lat


def sun_for(args: argparse.Namespace):
    """(direction towards the sun in heightfield space, azimuth deg, elevation deg) for
    ``--sun-time`` seen from ``--sun-at`` or the tile set's bounds centre; None without
    --sun-time. RenderError naming what is missing."""
    if args.sun_time is None:
        if args.sun_at is not None:
            raise RenderError("--sun-at needs --sun-time ISO8601")
        return None
    where = args.sun_at
    if where is None:
        tj = args.input / "tilejson.json"
        if not tj.is_file():
            raise RenderError(f"{args.input}: --sun-time on a file (not a tile set) needs --sun-at LON,LAT")
        w, s, e, n = json.loads(tj.read_text(encoding="utf-8"))["bounds"]
        where = (0.5 * (w + e), 0.5 * (s + n))
    pos = sun_position(where[0], where[1], args.sun_time)
    return sun_direction(pos.azimuth, pos.elevation), pos.azimuth, pos.elevation


def with_clock_sun(camera: dict, direction) -> dict:
    """``camera`` (a CAMERA.json dict) lit by the sun in ``direction`` (heightfield space), its other
    light settings kept; RenderError when the camera's light is a point light."""
    light = dict(camera.get("light") or {})
    if light.get("kind", "sun") != "sun":
        raise RenderError(f"--sun-time sets the sun, but the camera's light is {light.get('kind')!r}")
    return dict(camera, light=dict(light, kind="sun", direction=list(direction)))


def _sun_text(sun) -> str:
    return "" if sun is None else f", sun az {sun[1]:.2f} el {sun[2]:.2f} deg"


STREAM_CAMERA_KEYS = {"light", "water", "atmosphere"}
"""What a --camera file may hold on the streaming path (the view comes from --view)."""


def _streaming(args: argparse.Namespace) -> bool:
    return (args.view is not None or args.budget_mb is not None or args.ortho or args.sse is not None or args.json
            or args.imagery is not None)


def _refinement_text(sel) -> str:
    """", N refinement colour pages (zooms [..], B B)" where the set's colour is finer than its heights."""
    if sel.colour_maxzoom <= sel.pyramid.maxzoom:
        return ""
    zooms = sorted({z for z, _, _ in sel.refinement})
    return (f", {len(sel.refinement)} refinement colour pages of {sel.refinement_capacity} (zooms {zooms}, "
            f"{sel.refinement_bytes} B)")


def run_stream(args: argparse.Namespace) -> int:
    """The streaming path: select the view's cut inside the budget, render it (stream_render)."""
    from ingest.tileset import TileSet, TileSetError

    from . import stream_render as SR   # numpy + camera at import; OpenGL only when render_cut draws
    from .stream import DEFAULT_BUDGET_MB, DEFAULT_SSE_PX, parse_view, select

    def fail(msg: str) -> int:
        print(f"heightcast render: {msg}", file=sys.stderr)
        return 2

    if args.view is None:
        return fail("the streaming options (--budget-mb, --sse, --ortho, --imagery, --json) need --view LON,LAT,H,DIST,AZ,EL,FOV")
    if not args.input.is_dir():
        return fail(f"{args.input}: --view renders a tile set folder, not a file")
    for flag, given in (("--zoom", args.zoom is not None), ("--spacing", args.spacing is not None),
                        ("--wrap", args.wrap)):
        if given:
            return fail(f"{flag} is not for the streaming path (--view gives the camera; levels come from the budget)")
    if args.mode not in SR.MODES:
        return fail(f"--mode {args.mode} is not streamed yet (streaming runs {', '.join(SR.MODES)})")
    effects = {}
    if args.camera is not None:
        # the light and water of a CAMERA.json, read as the array path reads them (scene.make_scene; frame units)
        try:
            effects = json.loads(args.camera.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            return fail(f"{args.camera}: {exc}")
        except OSError as exc:
            return fail(f"{exc.filename or ''}: {exc.strerror or exc}")
        if not isinstance(effects, dict):
            return fail(f"{args.camera}: a camera must be a JSON object, got {type(effects).__name__}")
        other = sorted(set(effects) - STREAM_CAMERA_KEYS)
        if other:
            return fail(f"{args.camera}: {other[0]!r} is not for the streaming path (--view gives the camera; "
                        f"--camera may carry only {', '.join(sorted(STREAM_CAMERA_KEYS))})")
        try:
            SR.effects(effects)          # checked before any page is read
        except RenderError as exc:
            return fail(f"{args.camera}: {exc}")
    try:
        sun = sun_for(args)
        if sun is not None:
            effects = with_clock_sun(effects, sun[0])
    except RenderError as exc:
        return fail(str(exc))
    budget = DEFAULT_BUDGET_MB if args.budget_mb is None else args.budget_mb
    sse = DEFAULT_SSE_PX if args.sse is None else args.sse
    w, h = args.size
    try:
        ts = TileSet(args.input)
        try:
            view = parse_view(args.view, ortho=args.ortho)
        except ValueError as exc:
            return fail(f"--view {args.view!r}: {exc}")
        t0 = time.perf_counter()
        try:
            sel = select(ts, view, w, h, budget_mb=budget, sse=sse, imagery=args.imagery != "off")
        except ValueError as exc:
            return fail(str(exc))
        t_select = time.perf_counter() - t0
        cut = SR.cut_from_tileset(ts, sel.drawn, args.surface, refinement=sel.refinement)
        r = SR.render_cut(cut, dict(sel.camera_json(), **effects), size=args.size, mode=args.mode, debug=args.debug,
                          samples=args.samples, atmosphere=args.atmosphere)
        write_png(r.image, args.out)
        if args.dump:
            r.save_dump(args.dump)
    except (RenderError, TileSetError) as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"{exc.filename or ''}: {exc.strerror or exc}")
    summary = dict(sel.summary(), drawn_bytes=cut.resident_bytes, sse=sse, budget_mb=budget,
                   hits=int(r.hit.sum()), pixels=int(r.hit.size), exhausted=int(r.exhausted.sum()),
                   mean_fetches=float(r.fetches.mean()), gl_renderer=r.gl_renderer,
                   select_seconds=t_select, render_seconds=r.seconds)
    if sun is not None:
        summary.update(sun_azimuth=sun[1], sun_elevation=sun[2])
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{args.out}: {w}x{h} {args.mode}/{args.surface} streamed on {r.gl_renderer}: {len(sel.drawn)} pages drawn "
              f"(zooms {summary['zooms']}){_refinement_text(sel)}, {sel.resident_bytes} B resident of "
              f"{int(sel.budget_bytes)} B, "
              f"{r.hit.mean():.1%} hit, {r.fetches.mean():.1f} mean fetches/pixel, "
              f"{t_select:.2f} s select + {r.seconds:.2f} s render{_sun_text(sun)}")
    return 0


def run(args: argparse.Namespace) -> int:
    from .accumulate import MAX_SAMPLES

    if not 1 <= args.samples <= MAX_SAMPLES:
        print(f"heightcast render: --samples must be from 1 to {MAX_SAMPLES}, got {args.samples}", file=sys.stderr)
        return 2
    if _streaming(args):
        return run_stream(args)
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
        sun = sun_for(args)
        if sun is not None:
            camera = with_clock_sun(camera, sun[0])
        if args.atmosphere is not None:
            camera = dict(camera, atmosphere=args.atmosphere)
        result = render(heights, colour, camera, mode=args.mode, surface=args.surface, size=args.size,
                        wrap=args.wrap or info.get("wrap", False), debug=args.debug, samples=args.samples)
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
          f"{int(result.exhausted.sum())} exhausted, {result.seconds:.2f} s ({info['kind']}){_sun_text(sun)}")
    return 0
