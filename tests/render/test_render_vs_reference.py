"""GPU hits against the CPU reference ray caster, pixel by pixel (render.render: the stream program
over a one-level cut of the array; the reference in that frame, reference.stream_frame).

For dda and maxmip, both surface models, orthographic and perspective cameras, grazing views and a
camera inside the box, on synthetic, adversarial and real maps: hit or miss agrees on every pixel and
hit points agree within 1e-3 texel. Pixels whose reference answer flips when the ray origin moves by
2e-4 texel sideways (knife edges a float32 renderer cannot decide) are excluded and counted; they
must stay under 1 % of the image. classic is expected to differ: the test reports by how much.
"""
from __future__ import annotations

import numpy as np
import pytest

from tests.render import render_cases as rc
from tests.helpers import require
from tests.render import reference as ref
from server.headless import render as R

pytestmark = pytest.mark.gl   # every test here draws through EGL

SIZE = (96, 72)
POS_TOL = 1e-3


def _maps():
    out = [("holes", rc.smooth_with_holes(), False), ("spikes", rc.spikes(), False), ("walls", rc.walls(), False),
           ("plateaus", rc.plateaus(), False), ("strip", rc.strip(), False),
           ("column", np.ascontiguousarray(rc.strip().T), False),           # N x 1: one column
           ("two_rows", np.vstack([rc.strip(), rc.strip()[:, ::-1]]), False),   # the thinnest bilinear map
           ("pow2_plus_1", rc.smooth_with_holes(65, 33), False),           # 65 x 33 samples in a 128 x 64 texture
           ("fractal_wrap", rc.fractal(64), True)]
    return out


MAPS = _maps()


def cameras(name: str, h: np.ndarray) -> dict[str, dict]:
    """render_cases' views of ``h``; the column gets the strip's views carried over to it, so that it
    is seen broadside as the strip is (its own would look along it, end-on). The column is the strip
    transposed with north-up rows, so the strip's x = j becomes the column's y = N - j (mirrored) and
    its y becomes x: the "inside" eye stays above the same sample."""
    if name != "column":
        return rc.cameras_for(h)
    n = rc.strip().shape[1]
    carry = lambda p: [p[1], n - p[0], p[2]]  # noqa: E731
    return {k: dict(c, eye=carry(c["eye"]), target=carry(c["target"])) for k, c in rc.cameras_for(rc.strip()).items()}
CAMERAS = ["perspective", "ortho", "grazing", "inside"]


def compare(h, cam, mode, surface, wrap=False):
    """Render, trace the same rays on the CPU, return (result, reference, stats dict)."""
    r = R.render(h, None, cam, mode=mode, surface=surface, size=SIZE, wrap=wrap)
    v = ref.frame_of(r).view(r.origin, r.direction)
    gh = r.hit.ravel()
    ok = ~v.ambiguous
    both = gh & v.hit & ok
    err = np.linalg.norm(r.position.reshape(-1, 3)[both].astype(np.float64) - v.position[both], axis=1)
    stats = {
        "pixels": gh.size, "ambiguous": int(v.ambiguous.sum()), "gpu_hits": int(gh.sum()),
        "ref_hits": int(v.hit.sum()), "hit_mismatch": int(((gh != v.hit) & ok).sum()),
        "max_pos_err": float(err.max()) if err.size else 0.0,
        "pos_err_over_tol": int((err > POS_TOL).sum()), "exhausted": int(r.exhausted.sum()),
        "mean_fetches": float(r.fetches.mean()),
    }
    return r, v, stats


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("mode", ["dda", "maxmip"])
@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("name,h,wrap", MAPS, ids=[m[0] for m in MAPS])
def test_exact_modes_match_reference(name, h, wrap, camera, mode, surface):
    rc.gl_context_or_skip()
    cam = cameras(name, h)[camera]
    r, v, st = compare(h, cam, mode, surface, wrap)
    assert st["exhausted"] == 0, st
    assert st["ambiguous"] <= 0.01 * st["pixels"], st
    assert st["hit_mismatch"] == 0, st
    assert st["pos_err_over_tol"] == 0, st
    # 1 x N and N x 1 maps too: bilinear patches run between texel centres and the clamped edge
    # samples, so one row of samples is a surface one texel wide
    assert st["ref_hits"] > min(0.02 * st["pixels"], 50), f"view sees almost no terrain: {st}"


def test_maxmip_matches_reference_on_san_francisco(usgsdem_dir):
    rc.gl_context_or_skip()
    h = rc.san_francisco()
    require(h is not None, f"{rc.SF_NPY} (GDAL's reading of San_Fran_North.dem)")
    assert np.isnan(h).any(), "the crop should include part of the void collar"
    for camera in ("perspective", "grazing", "inside"):
        for surface in ("voxel", "bilinear"):
            _, _, st = compare(h, rc.cameras_for(h)[camera], "maxmip", surface)
            assert st["exhausted"] == 0 and st["hit_mismatch"] == 0 and st["pos_err_over_tol"] == 0, (camera, surface, st)
            assert st["ambiguous"] <= 0.01 * st["pixels"], st


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_classic_differs_from_reference_and_reports_by_how_much(surface, record_property, capsys):
    rc.gl_context_or_skip()
    h = rc.spikes()
    rows = []
    for camera in ("perspective", "grazing"):
        _, _, st = compare(h, rc.cameras_for(h)[camera], "classic", surface)
        share = st["hit_mismatch"] / st["pixels"]
        rows.append((camera, share, st["max_pos_err"]))
        record_property(f"classic_{surface}_{camera}_hit_mismatch_share", share)
        record_property(f"classic_{surface}_{camera}_max_pos_err_texels", st["max_pos_err"])
    with capsys.disabled():
        for camera, share, err in rows:
            print(f"\nclassic/{surface}/{camera}: {100 * share:.2f}% of pixels hit/miss differ, "
                  f"max hit-point error {err:.3g} texels")
    # the reference can tell: the fixed step misses thin spikes somewhere
    assert any(share > 0 or err > POS_TOL for _, share, err in rows)


def test_exact_modes_match_reference_on_jacksboro(usgsdem_dir):
    """A second real DEM (3 arc-second geographic posts; GDAL's reading), a crop in texels of ~83 m."""
    rc.gl_context_or_skip()
    npy = rc.TEST_DATA / "reference" / "jacksboro_geo.dem.npy"
    require(npy.is_file(), f"{npy} (GDAL's reading of the Jacksboro DEM)")
    h = np.load(npy).astype(np.float32)[100:196, 120:240] / np.float32(83.0)
    for camera in ("perspective", "grazing"):
        for mode in ("dda", "maxmip"):
            for surface in ("voxel", "bilinear"):
                _, _, st = compare(h, rc.cameras_for(h)[camera], mode, surface)
                assert st["exhausted"] == 0 and st["hit_mismatch"] == 0 and st["pos_err_over_tol"] == 0, \
                    (camera, mode, surface, st)
                assert st["ambiguous"] <= 0.01 * st["pixels"], st
                assert st["ref_hits"] > 0.05 * st["pixels"], st
