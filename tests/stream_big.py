"""The 32,768^2-post synthetic set, one view of it, without writing the set (issue 13's big test).

A whole 32,768^2 set is 21,845 tiles and ~400 s to write; a view at sse 1 px needs about a hundred
of them. So: the headless Python selection (``server.headless.stream.select``, held to the
viewer's TypeScript residency by tests/render/test_stream_residency.py) runs on the *virtual*
set (``ingest.synthetic.virtual_set``: the whole set's TileJSON and metadata, no tiles) for the
view, canvas, budget and sse of the test, and ``ingest.synthetic`` (tiles mode) writes exactly the
tiles that view can ask for: every page of its wanted tree (the wanted leaves, what the view
fetches with no budget at all, and their ancestors up to minzoom). They are the whole set's tiles
byte for byte, and the set carries the whole set's TileJSON and metadata and a ranges.json that
bounds every written tile by the metadata's min/max (ingest.synthetic tiles mode), so both hosts
bound every subtree as on the virtual set. A host that asks for any other tile gets a 404: it
disagrees with the selection.

    python -m tests.stream_big --out DIR [--view V ...] [--size WxH] [--budget-mb 64] [--sse 1]

writes the set at DIR (the union of the views' tiles) and prints JSON: views, size, budget_mb, sse,
tiles (z/x/y written), selections (per view: the Selection's summary at the budget, drawn and
resident keys; selection: the first view's), seconds.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

from ingest import synthetic as SYN
from ingest.cli_options import image_size
from server.headless.stream import parse_view, select

SIDE = 32768
SEED = 1
NAME = "syn32k-view"
VIEW = "-122.167969,37.019969,1000,3000,-135,20,50"
"""Over the middle of the set, 3 km from a point 1 km up, 20 degrees down, looking north-east:
at 610 x 420 px and sse 1 its wanted cut spans z12..z17 (0.95 m posts nearest) in 84 pages; with
their ancestors 128 pages (78 MiB) would stay resident, so a 64 MiB budget (109 pages) binds and
must evict ancestors while it draws every wanted page."""
UNBOUNDED_MB = 1.0e5


def keys(ss) -> list[tuple[int, int, int]]:
    return [tuple(int(t) for t in k.split("/")) for k in ss]


def view_tiles(view: str, width: int, height: int, sse: float = 1.0) -> tuple[SYN.VirtualSet, list[tuple[int, int, int]]]:
    """The virtual set and every tile a view can fetch: the unbounded selection's resident pages
    and the wanted leaves, with their ancestors."""
    v = SYN.virtual_set(SIDE, seed=SEED, name=NAME)
    sv = parse_view(view)
    free = select(v, sv, width, height, budget_mb=UNBOUNDED_MB, sse=sse)
    wanted = set(keys(free.resident)) | set(free.wanted)
    return v, SYN.with_ancestors(wanted, v.terrain.minzoom)


def write_view_set(out: Path, view: str | Sequence[str] = VIEW, width: int = 610, height: int = 420,
                   budget_mb: float = 64.0, sse: float = 1.0) -> dict:
    """Write the tiles of the 32,768^2 set that ``view`` (a v= value, or several: the union of their
    tiles) can fetch at ``out``; what it wrote and each view's selection at ``budget_mb`` (the
    first view's as ``selection``; see the module docstring)."""
    t0 = time.perf_counter()
    views = [view] if isinstance(view, str) else list(view)
    tiles: set[tuple[int, int, int]] = set()
    sels = {}
    for v in views:
        vset, ts = view_tiles(v, width, height, sse)
        tiles.update(ts)
        sel = select(vset, parse_view(v), width, height, budget_mb=budget_mb, sse=sse)
        sels[v] = dict(sel.summary(), drawn_keys=["/".join(map(str, d)) for d in sel.drawn],
                       resident_keys=list(sel.resident))
    todo = sorted(tiles, key=lambda t: (t[0], t[2], t[1]))
    SYN.write_synthetic(out, SIDE, seed=SEED, tiles=todo)
    return {"view": views[0], "views": views, "size": [width, height], "budget_mb": budget_mb, "sse": sse,
            "tiles": ["/".join(map(str, t)) for t in todo], "selection": sels[views[0]], "selections": sels,
            "seconds": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.stream_big", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--view", action="append", help="a v= value (repeat for several; default VIEW)")
    ap.add_argument("--size", type=image_size, default=(610, 420))
    ap.add_argument("--budget-mb", type=float, default=64.0)
    ap.add_argument("--sse", type=float, default=1.0)
    a = ap.parse_args(argv)
    r = write_view_set(a.out, a.view or VIEW, a.size[0], a.size[1], a.budget_mb, a.sse)
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
