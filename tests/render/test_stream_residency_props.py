"""Properties of the Python residency (server/headless/stream) over random camera paths, budgets,
request caps and pages that land late, fail or never come: the budget is never exceeded, the drawn
cut is resident and covers without overlap, nothing drawn or pending is evicted, roots stay, and
once the roots have landed there is never a hole. (Parity with the TypeScript module is
test_stream_residency.py; these hold the rules themselves.)"""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ingest.synthetic import make_terrain
from ingest.tileset import make_tilejson
from server.headless.stream import Residency, StreamView, converge, frame_setup
from server.headless.stream.quadtree import node_key, parse_key, roots
from server.headless.stream.view import stream_camera

T = make_terrain(32768)
TJ = make_tilejson("syn32k", T.bounds, T.minzoom, T.maxzoom)


class _Set:
    tilejson, metadata = TJ, {"min": 81.06, "max": 1641.75}


P, HR, BOX = frame_setup(_Set())
W, S, E, N = T.bounds

views = st.builds(  # mostly over the set, distances log-uniform from 200 m to 80 km
    StreamView,
    lon=st.floats(W - 0.05, E + 0.05), lat=st.floats(S - 0.05, N + 0.05), height=st.floats(0, 2500),
    distance=st.floats(2.3, 4.9).map(lambda e: 10 ** e), azimuth=st.floats(-180, 180), elevation=st.floats(-5, 89.5),
    fovy=st.floats(15, 100), projection=st.sampled_from(["perspective", "perspective", "perspective", "orthographic"]))


def _ancestors(key: str):
    z, x, y = parse_key(key)
    while z > P.minzoom:
        z, x, y = z - 1, x >> 1, y >> 1
        yield node_key(z, x, y)


@pytest.mark.slow  # ~10 s: 60 random camera paths of up to 4 views x 12 updates
@settings(max_examples=60, deadline=None)
@given(path=st.lists(views, min_size=1, max_size=4), budget=st.one_of(st.floats(8, 48), st.floats(8, 256)),
       max_requests=st.one_of(st.just(math.inf), st.integers(1, 40)), sse=st.sampled_from([0.75, 1.0, 2.0, 4.0]),
       fate=st.lists(st.sampled_from(["land", "land", "land", "fail", "later"]), min_size=1, max_size=64),
       size=st.sampled_from([(320, 240), (1280, 720), (1920, 1080)]))
def test_budget_cut_and_roots_hold_on_any_camera_path(path, budget, max_requests, sse, fate, size):
    r = Residency(P, height_range=HR, budget_mb=budget, sse=sse, max_requests=max_requests)
    root_keys = {node_key(*k) for k in roots(P)}
    late: list[str] = []
    k = 0
    for view in path:
        cam = stream_camera(view.to_frame(P), *size, BOX)
        for _ in range(12):  # updates with pages in flight
            u = r.update(cam)
            assert u.resident_bytes + u.pending_bytes <= r.budget_bytes
            assert len(r.resident_keys()) + len(r.pending_keys()) <= r.capacity
            drawn = {n.key for n in u.drawn}
            assert len(drawn) == len(u.drawn) and all(r.is_resident(d) for d in drawn)
            assert not any(a in drawn for d in drawn for a in _ancestors(d))  # covers once: no overlap
            assert not set(u.evict) & (drawn | set(r.pending_keys()) | root_keys)
            if root_keys <= set(r.resident_keys()):
                assert not u.holes
            for n in u.queue:  # some pages land now, some fail, some come an update later
                f = fate[k % len(fate)]
                k += 1
                if f == "land":
                    r.landed(n.key)
                elif f == "fail":
                    r.failed(n.key)
                else:
                    late.append(n.key)
            for key in late[:-1]:
                r.landed(key)
            late = late[-1:]
        for key in late:
            r.landed(key)
        late = []
        u, _, _ = converge(r, cam)  # then every request lands
        assert not u.queue and not u.holes
        assert u.resident_bytes <= r.budget_bytes
        if u.complete:
            assert {n.key for n in u.drawn} == {n.key for n in u.wanted}
