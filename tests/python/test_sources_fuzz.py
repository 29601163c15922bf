"""Mutated GeoTIFFs and images through open_grid: an IngestError or a grid, never another exception."""
from __future__ import annotations

import shutil
import subprocess

import imagecodecs
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import require
from ingest import sources
from ingest.errors import IngestError

pytestmark = pytest.mark.gdal  # the seed files come from gdal_translate

_files: dict[str, bytes] = {}


@pytest.fixture(scope="module")
def seeds(usgsdem_dir, tmp_path_factory):
    require(shutil.which("gdal_translate") is not None, "gdal-bin")
    d = tmp_path_factory.mktemp("seeds")
    tif = d / "jb.tif"
    subprocess.run(["gdal_translate", "-q", "-of", "GTiff", "-co", "COMPRESS=DEFLATE", "-srcwin", "0", "0", "64", "64",
                    str(usgsdem_dir / "jacksboro_geo.dem"), str(tif)], check=True)
    png = imagecodecs.png_encode(np.arange(64 * 48, dtype=np.uint16).reshape(48, 64))
    pgm = b"P5\n64 48\n65535\n" + np.arange(64 * 48, dtype=">u2").tobytes()
    return {"tif": tif.read_bytes(), "png": png, "pgm": pgm}, d


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(kind=st.sampled_from(["tif", "png", "pgm"]), cut=st.floats(0.05, 1.0),
       flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=6))
def test_mutated_files_give_ingest_errors_only(seeds, kind, cut, flips):
    data, d = seeds
    b = bytearray(data[kind][: max(8, int(len(data[kind]) * cut))])
    for where, value in flips:
        b[min(len(b) - 1, int(where * len(b)))] = value
    f = d / f"m.{kind}"
    f.write_bytes(bytes(b))
    try:
        g = sources.open_grid(f, extent=(0, 0, 64, 48))
    except IngestError:
        return
    assert g.elevation.dtype == np.float32 and g.elevation.ndim == 2
