"""The headless half of the browser/headless parity test (viewer.test.mjs).

    python tests/browser/headless_frame.py INPUT CAMERA.json OUTDIR --mode M --surface S --debug D --size WxH

(also imported by tests/browser_firefox: ``frame()`` returns the arrays instead of writing them)

Renders INPUT with the real CLI (``python -m server.cli render ... --out frame.png --dump dump.npz``)
and turns what it wrote into files a Node test reads without numpy: ``heights.f32`` (float32 little
endian, texels as the shader saw them, row 0 = south, NaN void), ``frame.rgba`` (the PNG's RGBA8,
rows top-down), ``hit.u8`` (1 where the view ray met the terrain, rows top-down), ``edge.u8`` (hits
within 0.01 texel of a cell side) and ``frame.json`` (sizes, the heat map's full-scale fetch count,
the GL renderer).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np


class RenderFailed(RuntimeError):
    """The CLI exited non-zero; the message is its output."""


def frame(input_path: str, camera_path: str, outdir: Path, *, mode: str, surface: str, debug: str,
          size: str) -> dict:
    """Run ``heightcast render`` (the CLI, as a user would) and return what it wrote as arrays:
    heights (float32 texels, row 0 = south, NaN void), image (RGBA8, rows top-down), hit, edge
    (hits within 0.01 texel of a cell side: there the side's two cells, two patches or a voxel's
    top and wall, give different normals and float rounding decides which a renderer takes) and
    meta (sizes, heat_max, gl_renderer, mean_fetches, the CLI's line)."""
    outdir.mkdir(parents=True, exist_ok=True)
    png, dump = outdir / "frame.png", outdir / "dump.npz"
    cmd = [sys.executable, "-m", "server.cli", "render", str(input_path), "--camera", str(camera_path), "--mode", mode,
           "--surface", surface, "--debug", debug, "--size", size, "--out", str(png), "--dump", str(dump)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[2])
    if proc.returncode != 0:
        raise RenderFailed(proc.stdout + proc.stderr)

    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(png))
    image = inp.read_image(0, 0, 0, 4, "uint8")
    inp.close()
    d = np.load(dump)
    heights = np.ascontiguousarray(d["heights"], dtype="<f4")
    frac = np.abs(d["position"][..., :2] - np.round(d["position"][..., :2]))
    meta = {"cols": int(heights.shape[1]), "rows": int(heights.shape[0]), "heat_max": float(d["heat_max"]),
            "width": int(image.shape[1]), "height": int(image.shape[0]),
            "gl_renderer": str(d["gl_renderer"]), "mean_fetches": float(d["fetches"].mean()),
            "cli": proc.stdout.strip()}
    return {"heights": heights, "image": np.ascontiguousarray(image, dtype=np.uint8), "hit": d["hit"],
            "edge": d["hit"] & (frac < 0.01).any(axis=-1), "meta": meta}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("camera")
    ap.add_argument("outdir", type=Path)
    ap.add_argument("--mode", required=True)
    ap.add_argument("--surface", required=True)
    ap.add_argument("--debug", default="none")
    ap.add_argument("--size", required=True)
    a = ap.parse_args()
    try:
        f = frame(a.input, a.camera, a.outdir, mode=a.mode, surface=a.surface, debug=a.debug, size=a.size)
    except RenderFailed as exc:
        print(exc, file=sys.stderr)
        return 1
    f["heights"].tofile(a.outdir / "heights.f32")
    f["image"].tofile(a.outdir / "frame.rgba")
    np.ascontiguousarray(f["hit"], dtype=np.uint8).tofile(a.outdir / "hit.u8")
    np.ascontiguousarray(f["edge"], dtype=np.uint8).tofile(a.outdir / "edge.u8")
    (a.outdir / "frame.json").write_text(json.dumps(f["meta"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
