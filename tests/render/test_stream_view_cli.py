"""``heightcast render TILESET --view ... --budget-mb N``: the streaming path of the render command
(server/headless/cli.py): stream.select names the view's drawn cut inside the budget, then
stream_render draws it with the Selection's camera. Real processes over real tile sets (a small
synthetic set and San Francisco North ingested from the shared USGS DEM):

- ``--json``'s resident_bytes never exceeds the budget (pages x 699,048 B, heights + chain + colour with mips),
  and a budget that binds gives fewer bytes than the default one while the view stays multi-level;
- ``--dump``'s per-pixel zoom: -1 on a miss, two or more zooms among the hits;
- two runs of one view give identical PNG bytes and dumps (no timing enters the selection);
- the GPU's hits equal the CPU reference (stream_reference.CutCaster, the port of cast.ts) on the
  decidable pixels of the selected cut, traced along the dump's own rays (test_stream_gpu's
  tolerances and assert_agrees);
- bad --view / --budget-mb / --mode / inputs are one-line errors with exit status 2.

The view strings start with "-" (western longitudes), so they are passed as ``--view=...``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ingest.synthetic import write_synthetic
from ingest.tileset import TileSet
from server.headless import stream_render as S
from server.headless.stream import MIB, parse_view, select
from tests.helpers import REPO, TEST_DATA, require
from tests.render import render_cases as rc
from tests.render import stream_reference as SR
from tests.render.test_stream_gpu import AMBIGUOUS_POS, DELTA, POS_TOL, assert_agrees

ENV = dict(os.environ, EGL_PLATFORM="surfaceless", PYOPENGL_PLATFORM="egl")
PAGE = 699_048                                     # bytes_per_page(256) with colour and its mips (docs/imagery.md)
SYN_VIEW = "-122.0032,37.0113,800,1200,-60,20,50"  # low over the middle of the 2,048^2 set, looking north-east
SF_VIEW = "-122.44,37.80,100,6000,-90,25,45"       # San Francisco North from the south, 6 km out


@pytest.fixture(scope="module")
def syn(tmp_path_factory):
    """A synthetic set of 2,048^2 posts at z17 (z14..z17, colour), relief 94..1,648 m."""
    out = tmp_path_factory.mktemp("viewcli") / "syn2048"
    write_synthetic(out, side=2048, seed=3)
    return out


@pytest.fixture(scope="module")
def sf(tmp_path_factory):
    """San Francisco North (30 m posts, a void collar) ingested: z10..z13."""
    src = TEST_DATA / "San_Fran_North.dem"
    require(src.is_file(), f"{src} (the shared USGS DEM test data)")
    from ingest.pipeline import run_ingest

    return run_ingest([src], tmp_path_factory.mktemp("viewcli") / "sf", executor="threads:2")


def _render(folder, view, tmp_path, name, *args):
    """Run ``heightcast render --view ... --json --dump``; return (summary, dump, png bytes)."""
    out, dump = tmp_path / f"{name}.png", tmp_path / f"{name}.npz"
    proc = subprocess.run([sys.executable, "-m", "server.cli", "render", str(folder), f"--view={view}", "--json",
                           "--dump", str(dump), "--out", str(out), *map(str, args)],
                          cwd=REPO, env=ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), dict(np.load(dump)), out.read_bytes()


def _check_summary(s: dict, budget_mb: float):
    assert s["resident_bytes"] <= budget_mb * MIB, s
    assert s["resident_bytes"] == s["pages"] * PAGE and s["budget_bytes"] == budget_mb * MIB, s
    assert s["drawn_bytes"] == s["drawn"] * PAGE <= s["resident_bytes"], s
    assert s["exhausted"] == 0, s


def _check_zoom(d: dict, summary: dict):
    assert (d["zoom"][~d["hit"]] == -1).all()
    assert set(np.unique(d["zoom"][d["hit"]]).tolist()) <= set(summary["zooms"])
    assert summary["hits"] == int(d["hit"].sum())


def _agrees_with_reference(folder, view: str, size, budget_mb: float, d: dict, surface: str = "bilinear") -> dict:
    """The CutCaster over the same selected cut (selected again here: deterministic), traced along
    the dump's rays; the stats test_stream_gpu.compare_modes computes."""
    ts = TileSet(folder)
    sel = select(ts, parse_view(view), *size, budget_mb=budget_mb)
    cut = S.cut_from_tileset(ts, sel.drawn, surface)
    assert cut.pyramid == sel.pyramid      # one frame (stream/quadtree.py) for the selection and the cut
    caster = SR.CutCaster(cut.pyramid, cut.drawn, cut.pages, cut.z_floor, cut.surface)
    v = SR.cut_reference(caster, d["origin"].reshape(-1, 3), d["direction"].reshape(-1, 3), delta=DELTA,
                         pos_tol=AMBIGUOUS_POS)
    gh = d["hit"].ravel()
    ok = ~v.ambiguous
    both = gh & v.hit & ok
    err = np.linalg.norm(d["position"].reshape(-1, 3)[both].astype(np.float64) - v.position[both], axis=1)
    return {"pixels": gh.size, "ambiguous": int(v.ambiguous.sum()), "gpu_hits": int(gh.sum()),
            "ref_hits": int(v.hit.sum()), "hit_mismatch": int(((gh != v.hit) & ok).sum()),
            "max_pos_err": float(err.max()) if err.size else 0.0, "pos_err_over_tol": int((err > POS_TOL).sum()),
            "zoom_mismatch": int((d["zoom"].ravel()[both] != v.zoom[both]).sum()),
            "exhausted": int(d["exhausted"].sum()), "zooms": sorted(set(v.zoom[v.hit].tolist()))}


@pytest.mark.gl
@pytest.mark.slow
def test_synthetic_view_multi_level_inside_budget_and_matches_reference(syn, tmp_path):
    rc.gl_context_or_skip()
    size = (64, 48)
    full, _, _ = _render(syn, SYN_VIEW, tmp_path, "full", "--size", "64x48")           # the default 192 MB
    s, d, png = _render(syn, SYN_VIEW, tmp_path, "seven", "--size", "64x48", "--budget-mb", 7)   # 10 pages of 699,048 B
    _check_summary(full, 192.0)
    _check_summary(s, 7.0)
    assert s["resident_bytes"] < full["resident_bytes"], (s, full)     # the budget binds ...
    assert s["complete"] and len(s["zooms"]) >= 2, s                  # ... and the view is still multi-level
    _check_zoom(d, s)
    assert len(set(np.unique(d["zoom"][d["hit"]]).tolist())) >= 2
    st = _agrees_with_reference(syn, SYN_VIEW, size, 7.0, d)
    print(st)
    assert_agrees(st)
    assert len(st["zooms"]) >= 2, st


@pytest.mark.gl
def test_two_runs_of_a_view_are_identical(syn, tmp_path):
    rc.gl_context_or_skip()
    a, da, pa = _render(syn, SYN_VIEW, tmp_path, "a", "--size", "96x72", "--budget-mb", 8)
    b, db, pb = _render(syn, SYN_VIEW, tmp_path, "b", "--size", "96x72", "--budget-mb", 8)
    assert pa == pb
    assert da.keys() == db.keys() and all(np.array_equal(da[k], db[k], equal_nan=da[k].dtype.kind == "f") for k in da)
    timing = {"select_seconds", "render_seconds"}
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}


@pytest.mark.gl
@pytest.mark.slow
def test_real_dem_view_budget_and_reference(sf, tmp_path):
    """San Francisco North: at 160 x 120 a 5 MB budget binds (8 pages of the 9 the default holds)
    and the view keeps three zooms; at 4 MB it falls back to coarser pages, still inside the
    budget; at 64 x 48 the GPU's hits equal the CPU reference over the selected two-level cut."""
    rc.gl_context_or_skip()
    full, _, _ = _render(sf, SF_VIEW, tmp_path, "full", "--size", "160x120")
    five, d5, _ = _render(sf, SF_VIEW, tmp_path, "five", "--size", "160x120", "--budget-mb", 5)
    four, d4, _ = _render(sf, SF_VIEW, tmp_path, "four", "--size", "160x120", "--budget-mb", 4)
    for s, mb in ((full, 192.0), (five, 5.0), (four, 4.0)):
        _check_summary(s, mb)
    assert four["resident_bytes"] < five["resident_bytes"] < full["resident_bytes"], (four, five, full)
    _check_zoom(d5, five)
    _check_zoom(d4, four)
    assert len(set(np.unique(d5["zoom"][d5["hit"]]).tolist())) >= 2, five
    small, ds, _ = _render(sf, SF_VIEW, tmp_path, "small", "--size", "64x48", "--budget-mb", 5, "--surface", "voxel")
    _check_summary(small, 5.0)
    assert len(set(np.unique(ds["zoom"][ds["hit"]]).tolist())) >= 2, small
    st = _agrees_with_reference(sf, SF_VIEW, (64, 48), 5.0, ds, surface="voxel")
    print(st)
    assert_agrees(st)


@pytest.mark.parametrize("args,message", [
    (["--view=1,2,3"], "--view"),
    (["--view=-122.0,37.0,0,-5,0,30,45"], "--view"),
    (["--view", SYN_VIEW.replace("-", "+", 1), "--budget-mb", "0"], "budget"),
    (["--view", SYN_VIEW.replace("-", "+", 1), "--sse", "-1"], "sse"),
    (["--budget-mb", "8"], "--view"),
    (["--view", SYN_VIEW.replace("-", "+", 1), "--camera", "EYE_CAMERA"], "'eye' is not for the streaming path"),
    (["--view", SYN_VIEW.replace("-", "+", 1), "--camera", "BAD_LIGHT"], "light.shadows"),
    (["--view", SYN_VIEW.replace("-", "+", 1), "--zoom", "15"], "--zoom"),
])
def test_bad_streaming_input_is_one_line_exit_2(syn, tmp_path, args, message):
    (tmp_path / "eye.json").write_text(json.dumps({"eye": [0, 0, 1], "target": [1, 1, 0]}))
    (tmp_path / "bad.json").write_text(json.dumps({"light": {"shadows": "soft"}}))
    args = [{"EYE_CAMERA": str(tmp_path / "eye.json"), "BAD_LIGHT": str(tmp_path / "bad.json")}.get(a, a) for a in args]
    proc = subprocess.run([sys.executable, "-m", "server.cli", "render", str(syn), *args, "--out", str(tmp_path / "x.png")],
                          cwd=REPO, env=ENV, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not (tmp_path / "x.png").exists()


def test_view_of_a_file_is_refused(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((8, 8), np.float32))
    proc = subprocess.run([sys.executable, "-m", "server.cli", "render", str(tmp_path / "h.npy"), f"--view={SYN_VIEW}",
                           "--out", str(tmp_path / "x.png")], cwd=REPO, env=ENV, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and "h.npy" in proc.stderr and "tile set" in proc.stderr, proc.stderr


def test_classic_soft_shadows_water_and_debug_stream(syn, tmp_path):
    """The streaming path takes the single-texture command's --mode classic, --debug and the light
    and water of a --camera file (frame units): penumbra light between 0 and 1, water pixels with
    reflections, the same cut as without them; the heat view differs from the shaded one."""
    level = 1000.0      # frame units: between the 20th and 35th percentile of this view's hits
    (tmp_path / "fx.json").write_text(json.dumps({"light": {"kind": "sun", "direction": [-0.5, 0.3, 0.6],
                                                            "shadows": "penumbra"},
                                                  "water": {"level": level}}))
    base, d0, _ = _render(syn, SYN_VIEW, tmp_path, "plain", "--size", "64x48", "--surface", "voxel")
    fx, d1, png = _render(syn, SYN_VIEW, tmp_path, "fx", "--size", "64x48", "--surface", "voxel",
                          "--camera", tmp_path / "fx.json")
    assert fx["drawn"] == base["drawn"] and fx["exhausted"] == 0, fx
    lit = d1["light"][d1["hit"] & ~d1["water"]]
    assert ((lit > 0) & (lit < 1)).sum() > 0 and (lit == 0).sum() > 10, np.unique(np.round(lit, 2))
    assert 10 < d1["water"].sum() < d1["water"].size and np.isfinite(d1["reflect_t"][d1["water"]]).any()
    cl, d2, _ = _render(syn, SYN_VIEW, tmp_path, "classic", "--size", "64x48", "--surface", "voxel", "--mode", "classic")
    assert cl["drawn"] == base["drawn"] and abs(int(d2["hit"].sum()) - int(d0["hit"].sum())) <= 0.05 * d0["hit"].size
    _, _, heat = _render(syn, SYN_VIEW, tmp_path, "heat", "--size", "64x48", "--surface", "voxel", "--debug", "heat")
    assert heat != (tmp_path / "plain.png").read_bytes()
