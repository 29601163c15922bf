"""The CPU reference of the streamed cast (stream_reference.CutCaster, a port of cast.ts) against
tests/render/reference.py, and the node table build_cut makes (no GL).

- voxel: a multi-level cut is one max-zoom heightfield with every texel of zoom z repeated
  2^(maxzoom - z) a side (stream_reference.flatten_voxel), so reference.py's DDA over it must give
  the same first hits: random cuts with a height step per level (every level border a wall),
  holes, random and grazing rays, on a tile-aligned set and on a window that clips its tiles;
- bilinear: a one-level cut is reference.py's bilinear surface shifted half a texel (samples at
  texel centres), away from the outer half-texel ring where the cut clamps;
- the node table: one root holding the window, children inside their parent, bounds that cover
  the children, every drawn node once with its layer, neighbours, and one-line errors.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from ingest.synthetic import make_terrain
from server.headless import stream_render as S
from server.headless.errors import RenderError
from tests.render import reference as ref
from tests.render import stream_reference as SR

ALIGNED = {"bounds": list(make_terrain(1024, maxzoom=17).bounds), "minzoom": 15, "maxzoom": 17}
# San Francisco North's bounds: a window that clips its tiles on every side
CLIPPED = {"bounds": [-122.50188792690923, 37.7490776056679, -122.3748322349897, 37.875677301480636],
           "minzoom": 11, "maxzoom": 13}


def _rays(rng, p: S.Pyramid, lo: float, top: float, n: int):
    """n rays: from above the set down onto it, and a third grazing (low, nearly horizontal)."""
    W, H = p.win.width, p.win.height
    o, d = [], []
    for i in range(n):
        target = np.array([rng.uniform(0, W), rng.uniform(0, H), rng.uniform(lo, top)])
        if i % 3 == 0:
            ang = rng.uniform(0, 2 * math.pi)
            src = target + np.array([math.cos(ang), math.sin(ang), 0]) * 1.5 * max(W, H)
            src[2] = rng.uniform(lo, top + 2)
        else:
            src = np.array([rng.uniform(-0.5 * W, 1.5 * W), rng.uniform(-0.5 * H, 1.5 * H), top + rng.uniform(5, 2 * max(W, H))])
        v = target - src
        o.append(src)
        d.append(v / np.linalg.norm(v))
    return np.array(o), np.array(d)


@pytest.mark.parametrize("tj", [ALIGNED, CLIPPED], ids=["aligned", "clipped"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_voxel_port_matches_reference_on_flattened_random_cuts(tj, seed):
    p = S.pyramid_from_tilejson(tj)
    rng = np.random.default_rng(seed)
    drawn = SR.random_cut(p, rng)
    assert len({d[0] for d in drawn}) >= 2, drawn
    cut = S.build_cut(p, drawn, SR.level_offset_pages(p, drawn, rng), "voxel", scale=1 / p.metres_per_texel)
    caster = SR.CutCaster(p, cut.drawn, cut.pages, cut.z_floor, "voxel")
    flat = SR.flatten_voxel(p, cut.drawn, cut.pages)
    assert np.isfinite(flat).sum() > 0.9 * flat.size          # the cut covers the window (holes aside)
    o, d = _rays(rng, p, cut.z_floor, cut.z_top, 600)
    hit, t, pos, zoom = SR.cast_rays(caster, o, d)
    bmin, bmax = [0, 0, cut.z_floor - 1e-6], [p.win.width, p.win.height, cut.z_top + 1e-6]
    t0, t1 = ref.box_interval(bmin, bmax, o, d)
    tr = ref.trace(flat, "voxel", o, d, t0, t1)
    assert hit.sum() > 200 and (~hit).sum() > 5, (hit.sum(), len(hit))   # misses: holes, grazing rays
    assert len(set(zoom[hit])) >= 2
    np.testing.assert_array_equal(hit, tr.hit)
    np.testing.assert_allclose(t[hit], tr.t[hit], rtol=0, atol=1e-6)
    # the zoom reported is the drawn node's under the hit (or beside it, on a wall)
    for i in np.nonzero(hit)[0][:50]:
        x, y = pos[i, 0], pos[i, 1]
        assert any(k[0] == zoom[i] and (r := p.rect(*k))[0] - 1e-6 <= x <= r[2] + 1e-6 and r[1] - 1e-6 <= y <= r[3] + 1e-6
                   for k in cut.drawn), (i, pos[i], zoom[i])


def test_bilinear_port_is_reference_bilinear_shifted_half_a_texel():
    p = S.pyramid_from_tilejson(ALIGNED)
    rng = np.random.default_rng(5)
    drawn = S.one_zoom(p, p.maxzoom)
    cut = S.build_cut(p, drawn, SR.level_offset_pages(p, drawn, rng, holes=False), "bilinear", scale=1 / p.metres_per_texel)
    caster = SR.CutCaster(p, cut.drawn, cut.pages, cut.z_floor, "bilinear")
    flat = SR.flatten_voxel(p, cut.drawn, cut.pages)        # one level at max zoom: the mosaic itself
    W, H = p.win.width, p.win.height
    # steep rays from above onto the interior; the reference's samples sit at x = j, ours at j + 1/2
    n = 500
    target = np.stack([rng.uniform(4, W - 4, n), rng.uniform(4, H - 4, n), np.full(n, cut.z_floor)], axis=1)
    src = target + np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), np.full(n, 8.0)], axis=1) * 3 * (cut.z_top - cut.z_floor)
    d = (target - src) / np.linalg.norm(target - src, axis=1)[:, None]
    hit, t, pos, _ = SR.cast_rays(caster, src, d)
    shift = np.array([0.5, 0.5, 0.0])
    bmin, bmax = [0, 0, cut.z_floor - 1e-6], [W - 1, H - 1, cut.z_top + 1e-6]
    t0, t1 = ref.box_interval(bmin, bmax, src - shift, d)
    tr = ref.trace(flat, "bilinear", src - shift, d, t0, t1)
    # rays that leave the reference's box without a hit pass over the outer ring: not comparable
    inner = tr.hit | ((src - shift + d * t1[:, None])[:, 2] <= cut.z_floor + 1e-3)
    assert inner.sum() > 0.9 * n
    np.testing.assert_array_equal(hit[inner], tr.hit[inner])
    np.testing.assert_allclose(t[inner & hit], tr.t[inner & hit], rtol=0, atol=1e-6)
    assert hit.sum() > 0.9 * n


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("tj", [ALIGNED, CLIPPED], ids=["aligned", "clipped"])
def test_node_table_invariants(tj, surface):
    p = S.pyramid_from_tilejson(tj)
    rng = np.random.default_rng(11)
    drawn = SR.random_cut(p, rng)
    cut = S.build_cut(p, drawn, SR.level_offset_pages(p, drawn, rng), surface)
    tab = cut.table
    assert tuple(tab[0, 0]) == (0, 0, p.win.width, p.win.height)       # the root holds the window
    layers = {}
    seen_child = np.zeros(len(tab), int)
    for i, key in enumerate(cut.nodes):
        rect, (bound, layer, first, count), (ox, oy, texel, z) = tab[i, 0], tab[i, 1], tab[i, 2]
        assert z == key[0] and texel == 2 ** (p.maxzoom - key[0])
        assert tuple(rect) == pytest.approx(p.rect(*key))
        if layer >= 0:
            assert count == 0
            layers[key] = int(layer)
            pg = cut.pages[int(layer)]
            j0, j1, q0, q1 = (int(v) for v in tab[i, 3])
            own = pg[max(q0, 0):q1 + 1, max(j0, 0):j1 + 1]
            if np.isfinite(own).any():
                assert bound >= np.nanmax(own)      # covers its own samples (bilinear: and the neighbours')
        elif count == 0:                      # a placeholder slot: no child of the cut there
            assert bound <= -1e29 and key not in drawn
        else:
            assert count == 4                 # four slots, SW, SE, NW, NE
            kids = range(int(first), int(first + count))
            seen_child[list(kids)] += 1
            assert bound == max(tab[k, 1, 0] for k in kids)        # covers the children, exactly
            assert list(tab[i, 6]) == [tab[k, 1, 0] for k in kids]   # and keeps their bounds
            for slot, k in enumerate(kids):
                dx, dy = S.QUADRANTS[slot]
                assert cut.nodes[k] == (key[0] + 1, 2 * key[1] + dx, 2 * key[2] + dy)
                # the shader's child rectangle: the slot's quadrant of the tile, clipped to the parent's
                hs = 0.5 * texel * 256
                lo = np.maximum([ox + (slot & 1) * hs, oy + (slot >> 1) * hs], rect[:2])
                hi = np.minimum([ox + ((slot & 1) + 1) * hs, oy + ((slot >> 1) + 1) * hs], rect[2:])
                if tab[k, 1, 0] > -1e29:
                    assert tuple(np.concatenate([lo, hi])) == tuple(tab[k, 0])
    assert (seen_child[1:] == 1).all() and seen_child[0] == 0        # a tree: every node but the root once
    assert layers == {k: i for i, k in enumerate(cut.drawn)} and sorted(cut.drawn) == sorted(drawn)
    # neighbour layers: same zoom, drawn
    for key, layer in layers.items():
        i = cut.nodes.index(key)
        nb = list(tab[i, 4]) + list(tab[i, 5])
        for (dx, dq), v in zip(S.NEIGHBOURS, nb):
            want = layers.get((key[0], key[1] + dx, key[2] - dq), -1)
            assert v == want
    assert cut.resident_bytes == len(drawn) * S.bytes_per_page(256, colour=False)


def test_bytes_per_page_is_budget_ts():
    assert S.bytes_per_page(256) == 699_048              # docs/imagery.md "Budget", budget.ts
    assert S.bytes_per_page(256, colour=False) == 4 * 87_381
    assert S.bytes_per_page(1) == 8


def test_build_cut_refuses_bad_cuts_naming_the_node():
    p = S.pyramid_from_tilejson(ALIGNED)
    zero = lambda z, x, y: np.zeros((256, 256), np.float32)  # noqa: E731
    z16 = S.one_zoom(p, 16)
    (z, x, y) = z16[0]
    with pytest.raises(RenderError, match=f"{z}/{x}/{y}"):
        S.build_cut(p, z16 + [(17, 2 * x, 2 * y)], zero)          # a drawn node and its child
    with pytest.raises(RenderError, match="drawn twice"):
        S.build_cut(p, z16 + z16[:1], zero)
    with pytest.raises(RenderError, match="17/0/0"):
        S.build_cut(p, [(17, 0, 0)], zero)                         # not a tile of the pyramid
    with pytest.raises(RenderError, match="not 256 x 256"):
        S.build_cut(p, z16, lambda z, x, y: np.zeros((255, 256)))
    with pytest.raises(RenderError, match="surface"):
        S.build_cut(p, z16, zero, "smooth")
    with pytest.raises(RenderError, match="bounds"):
        S.pyramid_from_tilejson({"bounds": [1, 2, 0, 3], "minzoom": 1, "maxzoom": 2})


def test_bilinear_leaf_max_is_the_max_of_each_cells_samples_as_cutcaster_reads_them():
    """The bilinear chain's leaves (stream_render.leaf_max): cell (j, q), 0 <= j, q < T, joins the
    samples j..j+1 x q..q+1 with the neighbour / clamp rule; checked on every cell of the page's
    north and east edges (where neighbours or clamping enter) and a random sample of the rest."""
    p = S.pyramid_from_tilejson(ALIGNED)
    rng = np.random.default_rng(8)
    drawn = SR.random_cut(p, rng)
    cut = S.build_cut(p, drawn, SR.level_offset_pages(p, drawn, rng), "bilinear")
    caster = SR.CutCaster(p, cut.drawn, cut.pages, cut.z_floor, "bilinear")
    T = p.tile_size
    edge = [(j, T - 1) for j in range(T)] + [(T - 1, q) for q in range(T)]
    checked = 0
    for i, key in enumerate(cut.drawn):
        lm = S.leaf_max(cut, i)
        node = caster.drawn_at[key]
        cells = edge + [tuple(c) for c in rng.integers(0, T, (50, 2))]
        for j, q in cells:
            vals = [caster._sample(node, j + a, q + b) for a in (0, 1) for b in (0, 1)]
            finite = [v for v in vals if v == v]
            want = max(finite) if finite else S.VOID
            assert lm[q, j] == np.float32(want), (key, j, q, lm[q, j], vals)
            checked += 1
    assert checked > 1000
    # and the chain above reduces it: level 1 is the 2 x 2 max of the leaves
    lm = S.leaf_max(cut, 0)
    np.testing.assert_array_equal(S.max_chain(lm)[0], lm.reshape(T // 2, 2, T // 2, 2).max(axis=(1, 3)))
