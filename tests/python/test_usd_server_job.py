"""The server's export job (``server.jobs.run_export_job``, what ``GET /api/datasets/{id}/export.usdz``
queues) on tile sets ingested from the thin real DEMs: the two-profile file exports (it took 18 s
before the block layout, padded to 4097²), and a single profile fails with the one line the server
stores as the job's error (``server.worker._one_line``) and answers in its 404."""
from __future__ import annotations

import time

import numpy as np
import pytest
from pxr import Usd, UsdGeom

from ingest.errors import IngestError
from ingest.pipeline import run_ingest
from server.jobs import run_export_job
from server.worker import _one_line

pytestmark = pytest.mark.slow  # export jobs in worker processes (~2 s each)


def _tileset(usgsdem_dir, data_dir, name):
    run_ingest([usgsdem_dir / name], data_dir / "ts")
    return {"id": "job1", "folder": "ts", "kind": "export"}


def test_export_job_of_a_two_profile_dem_is_quick_and_opens(usgsdem_dir, tmp_path):
    job = _tileset(usgsdem_dir, tmp_path, "4619old_truncated.dem")
    seen = []
    t0 = time.perf_counter()
    run_export_job(tmp_path, job, lambda f, m: seen.append((f, m)))
    seconds = time.perf_counter() - t0
    out = tmp_path / "work" / "job1" / "export.usdz"
    stage = Usd.Stage.Open(str(out))
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    points = np.array(mesh.GetPointsAttr().Get())
    assert len(points) > 100 and np.isfinite(points).all()
    assert seen[-1][0] == 1.0
    # Generous (a loaded 2-core machine): the 4097² padding took 18 s here, the blocks 0.2 s.
    assert seconds < 8.0, seconds


def test_export_job_of_a_single_profile_fails_in_one_line_naming_the_shape(usgsdem_dir, tmp_path):
    job = _tileset(usgsdem_dir, tmp_path, "022gdeme_truncated")
    with pytest.raises(IngestError) as exc:
        run_export_job(tmp_path, job, lambda f, m: None)
    line = _one_line(exc.value)
    assert line == str(exc.value)  # already one line: the server shows it as written
    assert "x 1 (rows x columns)" in line and "no area" in line
