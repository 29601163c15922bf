#!/usr/bin/python3
"""The imagery before/after picture (issue 15 item 2): ``/usr/bin/python3 docs/images/make_imagery_demo.py``.

Debian's GDAL (the system python3) makes a stand-in orthophoto of San Francisco North at 7.5 m (4x the
DEM's 30 m: the DEM warped cubic, coloured by height, 20 m contour lines and a 200 m grid one fine pixel
wide, the sea blue), ``heightcast ingest --image`` tiles it to its own max zoom (heights z13, colour
z15), and ``heightcast render --view ... --imagery off|on`` draws the same view with the colour stopped
at the heights' zoom (left) and streamed on its own LOD (right). Writes
docs/images/imagery_before_after_sf_north.png; scratch in a temporary folder.
"""
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from osgeo import gdal

REPO = Path(__file__).resolve().parents[2]
DEM = Path(os.environ.get("HEIGHTCAST_TEST_DATA", REPO.parent / "shared" / "data" / "usgsdem")) / "San_Fran_North.dem"
VIEW = "-122.445,37.80,80,1500,-60,30,45"
OUT = REPO / "docs" / "images" / "imagery_before_after_sf_north.png"


def orthophoto(tmp: Path) -> Path:
    gdal.UseExceptions()
    d = gdal.Open(str(DEM))
    gt = d.GetGeoTransform()
    up = gdal.Warp(str(tmp / "dem_up.tif"), d, xRes=gt[1] / 4, yRes=abs(gt[5]) / 4, resampleAlg="cubic",
                   dstNodata=-32768)
    h = up.ReadAsArray().astype(np.float64)
    h[h <= -1000] = 0.0
    t = np.clip(h / 300, 0, 1)
    rgb = np.stack([90 + 120 * t, 120 + 80 * t, 70 + 90 * t])
    c = np.floor(h / 20)
    contour = np.zeros(h.shape, bool)
    contour[:, 1:] |= c[:, 1:] != c[:, :-1]
    contour[1:, :] |= c[1:, :] != c[:-1, :]
    yy, xx = np.indices(h.shape)
    grid = (xx % 27 == 0) | (yy % 27 == 0)          # 27 fine pixels = 202.5 m
    for mask, colour in ((grid, (200, 200, 190)), (contour, (60, 40, 30)), (h <= 1, (40, 70, 120))):
        for k in range(3):
            rgb[k][mask] = colour[k]
    o = gdal.GetDriverByName("GTiff").Create(str(tmp / "ortho.tif"), h.shape[1], h.shape[0], 3, gdal.GDT_Byte,
                                             ["TILED=YES", "COMPRESS=DEFLATE"])
    o.SetGeoTransform(up.GetGeoTransform())
    o.SetProjection(up.GetProjection())
    for k in range(3):
        o.GetRasterBand(k + 1).WriteArray(np.clip(rgb[k], 0, 255).astype(np.uint8))
    o = None
    return tmp / "ortho.tif"


def main() -> int:
    heightcast = REPO / ".venv" / "bin" / "heightcast"
    env = dict(os.environ, EGL_PLATFORM="surfaceless", PYOPENGL_PLATFORM="egl")
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        ortho = orthophoto(tmp)
        subprocess.run([heightcast, "ingest", str(DEM), "--image", str(ortho), "--out", str(tmp / "set")], check=True)
        for im in ("off", "on"):
            subprocess.run([heightcast, "render", str(tmp / "set"), f"--view={VIEW}", "--size", "640x400",
                            "--imagery", im, "--out", str(tmp / f"{im}.png")], check=True, env=env)
        # side by side (6 white columns between) through the venv's OpenImageIO
        subprocess.run([REPO / ".venv" / "bin" / "python", "-c", f"""
import numpy as np, OpenImageIO as oiio
a, b = (oiio.ImageBuf(p).get_pixels(oiio.UINT8)[..., :3] for p in ({str(tmp / "off.png")!r}, {str(tmp / "on.png")!r}))
c = np.concatenate([a, np.full((a.shape[0], 6, 3), 255, np.uint8), b], 1)
o = oiio.ImageOutput.create({str(OUT)!r}); o.open({str(OUT)!r}, oiio.ImageSpec(c.shape[1], c.shape[0], 3, "uint8"))
o.write_image(c); o.close()
"""], check=True)
    print(OUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
