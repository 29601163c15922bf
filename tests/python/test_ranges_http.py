"""GET /api/datasets/{id}/ranges.json over real HTTP: the set's subtree height ranges as written,
with the tiles' caching and CORS headers; 404 with a message for a set written before them."""
from __future__ import annotations

import json
import shutil

import pytest

from ingest import synthetic as S
from ingest.tileset import RANGES_FILE
from tests.python.server_harness import ServerProcess


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    data = tmp_path_factory.mktemp("ranges") / "data"
    S.write_synthetic(data / "samples" / "withranges", 512, seed=2)
    S.write_synthetic(data / "samples" / "old", 512, seed=3)
    (data / "samples" / "old" / RANGES_FILE).unlink()  # as a set ingested before ranges.json
    with ServerProcess(data) as srv, srv.client() as client:
        ids = {d["name"]: d["id"] for d in client.get("/api/datasets").json()}
        yield client, ids, data


def test_ranges_are_served_as_written_with_etag_and_cors(served):
    client, ids, data = served
    url = f"/api/datasets/{ids['withranges']}/ranges.json"
    r = client.get(url, headers={"Origin": "https://elsewhere.example"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/json")
    assert r.content == (data / "samples" / "withranges" / RANGES_FILE).read_bytes()
    doc = r.json()
    assert doc["format"] == "heightcast-subtree-ranges"
    assert len(doc["ranges"]) == 5 and all(lo <= hi for lo, hi in doc["ranges"].values())  # z16 + 4 z17 tiles
    assert r.headers["access-control-allow-origin"] == "*"
    head = client.head(url)  # HEAD mirrors GET, as for every read route
    assert head.status_code == 200 and head.content == b"" and head.headers["etag"] == r.headers["etag"]
    again = client.get(url, headers={"If-None-Match": r.headers["etag"]})
    assert again.status_code == 304 and again.headers["access-control-allow-origin"] == "*"


def test_a_set_without_ranges_and_unknown_sets_are_404(served):
    client, ids, _ = served
    r = client.get(f"/api/datasets/{ids['old']}/ranges.json")
    assert r.status_code == 404 and "has no ranges.json" in json.dumps(r.json())
    r = client.get("/api/datasets/ffffffffffffffffffffffffffffffff/ranges.json")
    assert r.status_code == 404
