"""What every test folder shares: where the repository and the real DEMs are, and ``require``.

Import it as ``from tests.helpers import require`` (pyproject's pytest ``pythonpath = ["."]`` puts
the repository root on ``sys.path``; ``tests`` is a namespace package).

``TEST_DATA`` is the folder of real USGS DEMs: ``$HEIGHTCAST_TEST_DATA``, default
``<repo>/../shared/data/usgsdem``. The node browser tests read the same variable with the same
default in ``tests/browser/harness.mjs`` (one definition per language).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
TEST_DATA = Path(os.environ.get("HEIGHTCAST_TEST_DATA", REPO.parent / "shared" / "data" / "usgsdem"))
ON_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def require(condition: bool, reason: str) -> None:
    """Skip when a system part is missing locally; under CI=true fail with the reason instead."""
    if condition:
        return
    if ON_CI:
        pytest.fail(f"missing system part (CI=true forbids skipping): {reason}")
    pytest.skip(reason)


def run_vitest(test_file: str, env: dict[str, str], timeout: float = 180) -> None:
    """Run one vitest file (a path from the repository root) with ``env`` added to the environment
    (the parity tests pass a dump path there: the TypeScript side writes its results for Python to
    compare); fail with the end of its output when it fails. Needs node and ``npm ci``."""
    vitest = REPO / "node_modules" / ".bin" / "vitest"
    require(shutil.which("node") is not None and vitest.exists(), "node and node_modules/.bin/vitest (npm ci)")
    proc = subprocess.run([str(vitest), "run", test_file], cwd=REPO, env=dict(os.environ, **env),
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


# ---------------------------------------------------------------------------------------------
# GDAL as referee (Debian's gdal-bin binaries; the venv's python has no GDAL)

DEBIAN_PYTHON = "/usr/bin/python3"
"""The system python with Debian's python3-gdal (``osgeo``), for making test files with GDAL."""

NAD27_TOWGS84 = "+ellps=clrk66 +towgs84=-8,160,176"
"""NAD27 pinned to our 3-parameter shift (EPSG:1173, ``ingest.crs``), so GDAL does not pick NADCON."""
NAD83_AS_WGS84 = "+ellps=GRS80 +towgs84=0,0,0"
"""NAD83 taken as WGS84, as ``ingest.crs`` takes it (GDAL could otherwise pick a 1-2 m transformation)."""


def pinned_srs(epsg: int) -> str:
    """A PROJ string for an EPSG code of NAD27 / NAD83 (geographic 4267 / 4269, UTM 267xx / 269xx)
    whose datum shift to WGS84 is the one ingest uses, for gdalwarp's ``-s_srs``."""
    datum = {267: NAD27_TOWGS84, 269: NAD83_AS_WGS84}.get(epsg // 100)
    if epsg in (4267, 4269):
        return f"+proj=longlat {NAD27_TOWGS84 if epsg == 4267 else NAD83_AS_WGS84} +no_defs"
    if datum is None or not 1 <= epsg % 100 <= 60:
        raise ValueError(f"EPSG:{epsg}: not a NAD27 / NAD83 UTM or geographic code")
    return f"+proj=utm +zone={epsg % 100} {datum} +units=m +no_defs"


def gdalwarp_tile_grid(sources, z: int, rng: tuple[int, int, int, int], tmp: Path,
                       srcnodata: float | None = None) -> "np.ndarray":
    """GDAL's mosaic of ``sources`` on the pixel grid of the XYZ tiles ``rng`` = (x0, y0, x1, y1)
    at zoom ``z``: float32 metres, (256 (y1-y0+1), 256 (x1-x0+1)), row 0 north, NaN void.

    sources: (path, PROJ string or None) pairs; a given string replaces the file's own CRS
    (``pinned_srs``) through a VRT. gdalwarp runs with ``-r bilinear -et 0`` (exact transform of
    every pixel) into EPSG:3857 on exactly the tiles' bounds; where sources overlap the *later*
    one's valid pixels win (gdalwarp's rule). srcnodata: ``-srcnodata`` for every source (default:
    each file's own nodata).
    """
    import subprocess

    import numpy as np

    from ingest.tiles import tile_bounds

    x0, y0, x1, y1 = rng
    nw, se = tile_bounds(z, x0, y0), tile_bounds(z, x1, y1)
    cols, rows = (x1 - x0 + 1) * 256, (y1 - y0 + 1) * 256
    tmp.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (src, srs) in enumerate(sources):
        if srs is None:
            paths.append(str(src))
            continue
        vrt = tmp / f"gdalwarp_src{i}.vrt"
        subprocess.run(["gdal_translate", "-q", "-of", "VRT", "-a_srs", srs, str(src), str(vrt)], check=True)
        paths.append(str(vrt))
    out = tmp / "gdalwarp_mosaic.bin"
    nodata = [] if srcnodata is None else ["-srcnodata", repr(float(srcnodata))]
    subprocess.run(["gdalwarp", "-q", "-overwrite", "-t_srs", "EPSG:3857", "-r", "bilinear", "-et", "0",
                    "-te", repr(nw.xmin), repr(se.ymin), repr(se.xmax), repr(nw.ymax),
                    "-ts", str(cols), str(rows), "-ot", "Float32", *nodata, "-dstnodata", "-99999",
                    "-of", "ENVI", *paths, str(out)], check=True)
    a = np.fromfile(out, dtype=np.float32).reshape(rows, cols)
    a[a == -99999] = np.nan
    return a
