"""The headless half of the browser/headless parity tests (viewer.test.mjs, tests/browser_firefox).

    python tests/browser/headless_frame.py TILESET OUTDIR --view V [--ortho] --mode M --surface S
        --debug D --size WxH [--budget-mb N] [--sse PX] [--camera LIGHT.json]

(also imported by tests/browser_firefox: ``frame()`` returns the arrays instead of writing them)

Renders the tile set folder TILESET through the streaming path with the real CLI
(``python -m server.cli render TILESET --view=V --budget-mb N --sse PX ... --out frame.png --dump
dump.npz --json``): the same residency rule as the viewer picks the drawn cut of the viewer's URL-hash
``v=`` view for a WxH picture, and stream.fragment.glsl draws it under EGL. What it wrote becomes
files a Node test reads without numpy: ``frame.rgba`` (the PNG's RGBA8, rows top-down), ``hit.u8``
(1 where the view ray met the terrain, rows top-down), ``edge.u8`` (hits within 0.02 texel, of the
hit page's zoom, of a texel side or a bilinear cell side) and ``frame.json`` (the CLI's summary:
pages drawn, zooms, resident bytes, mean fetches, the GL renderer; and heat_max, the fetch count the
heat map draws as full heat).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


class RenderFailed(RuntimeError):
    """The CLI exited non-zero; the message is its output."""


def frame(tileset: str | Path, outdir: Path, *, view: str, mode: str, surface: str, debug: str, size: str,
          ortho: bool = False, budget_mb: float = 192, sse: float = 1, camera: dict | None = None) -> dict:
    """Run ``heightcast render TILESET --view`` (the CLI, as a user would) and return what it wrote as
    arrays: image (RGBA8, rows top-down), hit, zoom (the hit page's zoom, -1 on a miss), edge (hits
    within 0.02 texel of the hit page's zoom of a texel side, or with ``surface`` bilinear of a
    cell side between texel centres: there two colour texels, two patches' normals or a voxel's top and wall meet and
    float rounding decides which a host takes) and meta (the CLI's --json summary plus heat_max and
    maxzoom). ``camera``: a CAMERA.json dict of ``light`` / ``water`` only (frame units)."""
    tileset, outdir = Path(tileset).resolve(), Path(outdir).resolve()
    outdir.mkdir(parents=True, exist_ok=True)
    png, dump = outdir / "frame.png", outdir / "dump.npz"
    cmd = [sys.executable, "-m", "server.cli", "render", str(tileset), f"--view={view}", "--budget-mb", str(budget_mb),
           "--sse", str(sse), "--mode", mode, "--surface", surface, "--debug", debug, "--size", size,
           "--out", str(png), "--dump", str(dump), "--json"]
    if ortho:
        cmd.append("--ortho")
    if camera is not None:
        (outdir / "light.json").write_text(json.dumps(camera))
        cmd += ["--camera", str(outdir / "light.json")]
    env = dict(os.environ)
    env.setdefault("EGL_PLATFORM", "surfaceless")
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env)
    if proc.returncode != 0:
        raise RenderFailed(proc.stdout + proc.stderr)
    summary = json.loads(proc.stdout)

    from PIL import Image

    from server.headless.scene_params import heat_max

    image = np.asarray(Image.open(png).convert("RGBA"))
    tj = json.loads((tileset / "tilejson.json").read_text(encoding="utf-8"))
    maxzoom, tile = int(tj["maxzoom"]), int(tj.get("tileSize", 256))
    d = np.load(dump)
    hit, pos = d["hit"], d["position"]
    zoom = d["zoom"]
    texel = 2.0 ** (maxzoom - np.where(zoom >= 0, zoom, maxzoom))  # the hit page's texel, frame units

    def near(f):  # a texel side (voxel tops and walls, colour texels); bilinear: a cell side too
        side = np.minimum(f, 1 - f) < 0.02
        return side | (np.abs(f - 0.5) < 0.02) if surface == "bilinear" else side

    edge = hit & (near(np.mod(pos[..., 0] / texel, 1)) | near(np.mod(pos[..., 1] / texel, 1)))
    meta = dict(summary, heat_max=heat_max(int(math.log2(tile)), surface), maxzoom=maxzoom,
                width=int(image.shape[1]), height=int(image.shape[0]))
    return {"image": np.ascontiguousarray(image, dtype=np.uint8), "hit": hit, "zoom": zoom, "edge": edge,
            "fetches": d["fetches"], "meta": meta}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tileset")
    ap.add_argument("outdir", type=Path)
    ap.add_argument("--view", required=True)
    ap.add_argument("--ortho", action="store_true")
    ap.add_argument("--mode", required=True)
    ap.add_argument("--surface", required=True)
    ap.add_argument("--debug", default="none")
    ap.add_argument("--size", required=True)
    ap.add_argument("--budget-mb", type=float, default=192)
    ap.add_argument("--sse", type=float, default=1)
    ap.add_argument("--camera", type=Path, help="CAMERA.json with light / water only")
    a = ap.parse_args()
    camera = json.loads(a.camera.read_text(encoding="utf-8")) if a.camera else None
    try:
        f = frame(a.tileset, a.outdir, view=a.view, ortho=a.ortho, mode=a.mode, surface=a.surface, debug=a.debug,
                  size=a.size, budget_mb=a.budget_mb, sse=a.sse, camera=camera)
    except RenderFailed as exc:
        print(exc, file=sys.stderr)
        return 1
    f["image"].tofile(a.outdir / "frame.rgba")
    np.ascontiguousarray(f["hit"], dtype=np.uint8).tofile(a.outdir / "hit.u8")
    np.ascontiguousarray(f["edge"], dtype=np.uint8).tofile(a.outdir / "edge.u8")
    (a.outdir / "frame.json").write_text(json.dumps(f["meta"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
