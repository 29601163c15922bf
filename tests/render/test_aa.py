"""Anti-aliasing by accumulation (issue 15 item 4; server/headless/accumulate.py, the stream program's
uJitter): an N-sample render is the mean of the N single renders at the R2 offsets aa_jitter(k)
(within the one rounding to RGBA8), its dump is the centre sample's, the edge error against a
64-sample reference falls with the sample count (bench/bench_aa.py measures the curve), the two
hosts' jitter sequences are the same numbers, and ``heightcast render --samples`` draws it.

Small: a 96 x 72 golden view (the hills, sun, water and bilinear surface of tests/golden), one
synthetic 512^2 tile set for the CLI; a few seconds on llvmpipe.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from server.headless import scene_params as P
from server.headless import stream_render as S
from server.headless.accumulate import MAX_SAMPLES, check_samples, edge_error, edge_pixels
from server.headless.array_cut import array_cut
from server.headless.errors import RenderError
from tests.helpers import REPO, run_vitest
from tests.render import render_cases as rc

SIZE = (96, 72)
VIEW = "hills_sun_water_maxmip_bilinear"
ENV = dict(os.environ, EGL_PLATFORM="surfaceless", PYOPENGL_PLATFORM="egl")
EDGE_FACTOR = 3.0
"""The 16-sample picture's edge error against the 64-sample reference is at most 1 / EDGE_FACTOR of
the 1-sample picture's (1/sqrt(N) would give 4; measured 4.8 on this view at 96 x 72, 4.3-5.0 on
bench/bench_aa.py's three views at 160 x 120, bench/results/aa.json)."""


@pytest.fixture(scope="module")
def view():
    rc.gl_context_or_skip()
    h, colour, camera, kw = rc.golden_views()[VIEW]
    return array_cut(h, colour, kw["surface"]), camera, kw["mode"]


@pytest.mark.gl
def test_n_samples_is_the_mean_of_the_n_jittered_single_renders(view):
    cut, camera, mode = view
    n = 4
    acc = S.render_cut(cut, camera, size=SIZE, mode=mode, samples=n)
    singles = [S.render_cut(cut, camera, size=SIZE, mode=mode, jitter=P.aa_jitter(k)) for k in range(n)]
    mean = np.mean([s.image.astype(np.float64) for s in singles], axis=0)
    assert np.abs(acc.image - mean).max() <= 0.5            # one rounding of the mean
    assert (np.abs(singles[0].image.astype(int) - singles[1].image) > 8).any(), "the jitter moves the rays"
    # the dump is the centre sample's: the k = 0 single render (jitter 0, 0) and the plain render
    plain = S.render_cut(cut, camera, size=SIZE, mode=mode)
    for field in ("hit", "node", "fetches", "water"):
        assert np.array_equal(getattr(acc, field), getattr(plain, field)), field
    assert np.array_equal(acc.t, plain.t, equal_nan=True)
    assert np.array_equal(singles[0].image, plain.image)


@pytest.mark.gl
def test_edge_error_at_16_samples_is_a_fraction_of_one_samples(view):
    cut, camera, mode = view
    ref = S.render_cut(cut, camera, size=SIZE, mode=mode, samples=64)
    one = S.render_cut(cut, camera, size=SIZE, mode=mode)
    sixteen = S.render_cut(cut, camera, size=SIZE, mode=mode, samples=16)
    edges = edge_pixels(one.hit, one.t)
    assert 0.02 < edges.mean() < 0.5, edges.mean()
    e1, e16 = edge_error(one.image, ref.image, edges), edge_error(sixteen.image, ref.image, edges)
    print(f"edge error at {SIZE[0]}x{SIZE[1]}: 1 sample {e1:.2f}, 16 samples {e16:.2f} ({e1 / e16:.1f}x less)")
    assert e1 > 2.0, f"the 1-sample picture aliases at its edges: {e1:.2f}"
    assert e16 * EDGE_FACTOR <= e1, f"edge error 1 sample {e1:.2f}, 16 samples {e16:.2f}"
    # away from the edges the samples agree more closely (smooth shading)
    inner = ~edges & one.hit
    assert edge_error(one.image, ref.image, inner) < e1 / 2


def test_the_hosts_jitter_sequences_are_the_same_numbers(tmp_path):
    out = tmp_path / "jitter.json"
    run_vitest("tests/web/accumulate.test.ts", {"HEIGHTCAST_AA_DUMP": str(out)})
    browser = json.loads(out.read_text())
    assert len(browser) == 64
    assert [list(P.aa_jitter(k)) for k in range(64)] == browser


def test_bad_sample_counts_are_refused_naming_the_value():
    for bad in (0, MAX_SAMPLES + 1, 2.5, True, "4"):
        with pytest.raises(RenderError, match=repr(bad).replace(".", r"\.")):
            check_samples(bad)
    assert check_samples(np.int64(8)) == 8
    with pytest.raises(RenderError, match="samples 4"):
        S.render_cut(array_cut(np.zeros((8, 8), np.float32)), {"eye": [4, -10, 10], "target": [4, 4, 0]},
                     samples=4, jitter=(0.1, 0.1))


@pytest.fixture(scope="module")
def syn(tmp_path_factory):
    """A synthetic 512^2 set (z16..z17)."""
    from ingest.synthetic import write_synthetic

    out = tmp_path_factory.mktemp("aa") / "syn512"
    write_synthetic(out, side=512, seed=3)
    return out


SYN_VIEW = "-122.0004,37.0004,300,700,-60,25,50"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "server.cli", "render", *map(str, args)], cwd=REPO, env=ENV,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.gl
def test_cli_samples_on_a_streamed_view(syn, tmp_path):
    from ingest.tileset import read_png

    out = {}
    for n in (1, 4):
        proc = _cli(syn, f"--view={SYN_VIEW}", "--size", "96x72", "--samples", n, "--out", tmp_path / f"{n}.png",
                    "--dump", tmp_path / f"{n}.npz")
        assert proc.returncode == 0, proc.stderr
        out[n] = (read_png(tmp_path / f"{n}.png"), dict(np.load(tmp_path / f"{n}.npz")))
    (img1, d1), (img4, d4) = out[1], out[4]
    assert np.array_equal(d1["hit"], d4["hit"]) and np.array_equal(d1["t"], d4["t"], equal_nan=True)
    differ = np.abs(img1[..., :3].astype(int) - img4[..., :3]).max(axis=2) > 2
    assert differ.any(), "--samples 4 changed the picture"
    edges = edge_pixels(d1["hit"], d1["t"])
    assert differ[edges].mean() > differ[~edges].mean(), "the change lies at the edges"


@pytest.mark.parametrize("args, message", [
    ([f"--view={SYN_VIEW}", "--samples", "0"], "--samples must be from 1 to 256, got 0"),
    ([f"--view={SYN_VIEW}", "--samples", "257"], "--samples must be from 1 to 256, got 257"),
])
def test_cli_bad_samples_is_one_line_exit_2(syn, tmp_path, args, message):
    proc = _cli(syn, *args, "--out", tmp_path / "x.png")
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"heightcast render: {message}"


@pytest.mark.gl
def test_cli_samples_on_a_heights_file(tmp_path):
    """The file path (render(): a one-level cut of the array) takes --samples too."""
    from ingest.tileset import read_png

    np.save(tmp_path / "h.npy", rc.fractal(64))
    imgs = {}
    for n in (1, 4):
        proc = _cli(tmp_path / "h.npy", "--size", "48x36", "--samples", n, "--out", tmp_path / f"{n}.png")
        assert proc.returncode == 0, proc.stderr
        imgs[n] = read_png(tmp_path / f"{n}.png")
    assert (np.abs(imgs[1][..., :3].astype(int) - imgs[4][..., :3]) > 2).any()
