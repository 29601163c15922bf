"""The server's small parts on their own: catalogue, token, rate limit, upload checks, TileJSON."""
from __future__ import annotations

import asyncio
import hmac
import os
import stat

import pytest

from server import auth, uploads
from server.catalogue import Catalogue, is_id, new_id
from server.ratelimit import RateLimiter
from server.routes.tiles import _matches, rewrite_tilejson


def test_catalogue_is_wal_and_claims_oldest_job_first(tmp_path):
    cat = Catalogue(tmp_path / "c.sqlite")
    assert cat.journal_mode() == "wal"
    a, b = new_id(), new_id()
    cat.add_upload(dataset_id=a, job_id="1" * 16, name="A", source_name="a.dem", source_kind="usgsdem",
                   source_bytes=10, input_rel="uploads/a.dem")
    cat.add_upload(dataset_id=b, job_id="2" * 16, name="B", source_name="b.dem", source_kind="usgsdem",
                   source_bytes=10, input_rel="uploads/b.dem")
    first = cat.claim_next()
    assert first.id == "1" * 16 and first.state == "running" and first.attempts == 1
    assert cat.claim_next().id == "2" * 16
    assert cat.claim_next() is None


def test_recover_requeues_running_jobs_then_fails_them_with_a_reason(tmp_path):
    path = tmp_path / "c.sqlite"
    cat = Catalogue(path)
    ds = new_id()
    cat.add_upload(dataset_id=ds, job_id="3" * 16, name="A", source_name=None, source_kind="usgsdem",
                   source_bytes=1, input_rel="uploads/x.dem")
    cat.claim_next()
    again = Catalogue(path)  # a restart: a new process opening the same file
    assert again.recover(max_attempts=2) == [("3" * 16, "re-queued")]
    job = again.job("3" * 16)
    assert job.state == "queued" and "restart" in job.message
    again.claim_next()  # attempt 2 is interrupted too
    assert Catalogue(path).recover(max_attempts=2) == [("3" * 16, "failed")]
    job = Catalogue(path).job("3" * 16)
    assert job.state == "failed" and "server restarted" in job.error
    assert Catalogue(path).dataset(ds).state == "failed"


def test_published_dataset_survives_reopen_and_delete_hides_it(tmp_path):
    cat = Catalogue(tmp_path / "c.sqlite")
    ds_id = cat.add_published(name="s", folder="samples/s", metadata={"minzoom": 0}, sample=True)
    cat2 = Catalogue(tmp_path / "c.sqlite")
    ds = cat2.dataset(ds_id)
    assert ds.state == "ready" and ds.metadata == {"minzoom": 0} and ds.sample
    assert cat2.mark_deleted(ds_id).state == "ready"
    assert [d.id for d in cat2.datasets()] == []
    assert "samples/s" in cat2.folders()  # remembered, so the folder is not adopted again


def test_ids_are_server_shaped():
    ids = {new_id() for _ in range(1000)}
    assert len(ids) == 1000 and all(is_id(i) for i in ids)
    for bad in ["../etc/passwd", "0" * 15, "0" * 17, "ABCDEF0123456789", "g" * 16, ""]:
        assert not is_id(bad)


def test_token_file_is_created_once_with_mode_0600(tmp_path):
    token, created = auth.load_or_create_token(tmp_path)
    assert created and len(token) >= 32
    assert stat.S_IMODE(os.stat(tmp_path / "token").st_mode) == 0o600
    again, created_again = auth.load_or_create_token(tmp_path)
    assert again == token and not created_again
    os.chmod(tmp_path / "token", 0o644)
    auth.load_or_create_token(tmp_path)
    assert stat.S_IMODE(os.stat(tmp_path / "token").st_mode) == 0o600


def test_env_token_wins_and_short_tokens_are_refused(tmp_path):
    assert auth.load_or_create_token(tmp_path, "x" * 20) == ("x" * 20, False)
    assert not (tmp_path / "token").exists()
    with pytest.raises(ValueError, match="at least 16"):
        auth.load_or_create_token(tmp_path, "short")


def test_bearer_check(monkeypatch):
    calls = []
    real = hmac.compare_digest
    monkeypatch.setattr(auth.hmac, "compare_digest", lambda a, b: calls.append(1) or real(a, b))
    tok = "t" * 24
    assert auth.bearer_ok(f"Bearer {tok}", tok) and auth.bearer_ok(f"bearer {tok}", tok)
    assert not auth.bearer_ok(f"Bearer {tok}x", tok)
    assert not auth.bearer_ok(f"Basic {tok}", tok)
    assert not auth.bearer_ok(None, tok) and not auth.bearer_ok("", tok)
    assert not auth.bearer_ok("Bearer \udcff", tok)
    assert len(calls) == 4  # every bearer comparison went through compare_digest


def test_rate_limiter_refills_at_its_rate():
    rl = RateLimiter(burst=3, rate=2.0)
    assert [rl.allow("a", now=0.0)[0] for _ in range(4)] == [True, True, True, False]
    ok, wait = rl.allow("a", now=0.0)
    assert not ok and wait == pytest.approx(0.5)
    assert rl.allow("b", now=0.0)[0]  # per client
    assert rl.allow("a", now=0.5)[0] and not rl.allow("a", now=0.5)[0]


def test_rate_limiter_table_is_bounded():
    rl = RateLimiter(burst=1, rate=0.0, max_clients=100)
    for i in range(1000):
        rl.allow(f"10.0.{i // 256}.{i % 256}", now=0.0)
    assert len(rl._buckets) == 100


def test_extension_contradicting_content_is_refused():
    png = b"\x89PNG\r\n\x1a\n" + b"\0" * 100
    with pytest.raises(uploads.UploadError) as err:
        uploads.check_kind("image", png, "quad.dem")
    assert err.value.status == 415 and "quad.dem" in err.value.message and "PNG" in err.value.message
    assert uploads.check_kind("image", png, "heights.png") == "image"
    assert uploads.check_kind("usgsdem", b"x", "no_extension") == "usgsdem"
    with pytest.raises(uploads.UploadError, match="zip archive.*expected a USGS"):
        uploads.check_kind(None, b"PK\x03\x04rest", "a.zip")


def _body(*chunks):
    async def gen():
        for c in chunks:
            yield c
    return gen()


def test_upload_over_the_limit_stops_and_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(uploads, "sniff_head", lambda head: "usgsdem")
    with pytest.raises(uploads.UploadError) as err:
        asyncio.run(uploads.receive(_body(b"a" * 3000, b"b" * 3000), content_type=None, content_length=None,
                                    filename="x.dem", dest_dir=tmp_path, stem="s", max_bytes=5000))
    assert err.value.status == 413 and "5000" in err.value.message
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(uploads.UploadError) as err:  # declared too large: refused before reading
        asyncio.run(uploads.receive(_body(), content_type=None, content_length="5001",
                                    filename="x.dem", dest_dir=tmp_path, stem="s", max_bytes=5000))
    assert err.value.status == 413 and "5001" in err.value.message


def test_multipart_file_field_is_streamed_to_disk(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(uploads, "sniff_head", lambda head: seen.append(head) or "usgsdem")
    payload = bytes(range(256)) * 40  # 10240 bytes, all byte values
    body = (b"--BOUND\r\nContent-Disposition: form-data; name=\"name\"\r\n\r\nMy quad\r\n"
            b"--BOUND\r\nContent-Disposition: form-data; name=\"file\"; filename=\"q.dem\"\r\n"
            b"Content-Type: application/octet-stream\r\n\r\n" + payload + b"\r\n--BOUND--\r\n")
    chunks = [body[i:i + 777] for i in range(0, len(body), 777)]
    up = asyncio.run(uploads.receive(_body(*chunks), content_type="multipart/form-data; boundary=BOUND",
                                     content_length=str(len(body)), filename=None, dest_dir=tmp_path,
                                     stem="abc", max_bytes=1 << 20))
    assert up.path == tmp_path / "abc.dem" and up.path.read_bytes() == payload
    assert up.filename == "q.dem" and up.fields == {"name": "My quad"} and up.size == len(payload)
    assert len(seen) == 1 and seen[0] == payload[:4096]


def test_multipart_without_file_field_is_refused(tmp_path):
    body = b"--B\r\nContent-Disposition: form-data; name=\"other\"\r\n\r\nx\r\n--B--\r\n"
    with pytest.raises(uploads.UploadError, match="no 'file' field"):
        asyncio.run(uploads.receive(_body(body), content_type="multipart/form-data; boundary=B",
                                    content_length=None, filename=None, dest_dir=tmp_path, stem="s",
                                    max_bytes=1 << 20))
    assert list(tmp_path.iterdir()) == []


def test_empty_upload_is_refused(tmp_path):
    with pytest.raises(uploads.UploadError) as err:
        asyncio.run(uploads.receive(_body(), content_type=None, content_length="0", filename=None,
                                    dest_dir=tmp_path, stem="s", max_bytes=10))
    assert err.value.status == 400 and "empty" in err.value.message


def test_tilejson_urls_point_at_this_server():
    tj = {"tilejson": "3.0.0", "tiles": ["height/{z}/{x}/{y}.png"], "minzoom": 0, "maxzoom": 12,
          "color_tiles": ["color/{z}/{x}/{y}.png"]}
    out = rewrite_tilejson(tj, "http://h:1/", "0123456789abcdef")
    assert out["tiles"] == ["http://h:1/api/datasets/0123456789abcdef/height/{z}/{x}/{y}.png"]
    assert out["color_tiles"] == ["http://h:1/api/datasets/0123456789abcdef/color/{z}/{x}/{y}.png"]
    assert out["maxzoom"] == 12


def test_if_none_match_parsing():
    assert _matches('"a", W/"b"', '"b"') and _matches("*", '"x"')
    assert not _matches('"a"', '"b"') and not _matches(None, '"b"')


def test_decompression_bound_refuses_high_ratios_only_above_the_floor(tmp_path):
    import numpy as np
    import tifffile

    from server.probe import check_decompression
    from tests.python.server_harness import bomb_geotiff

    bomb = bomb_geotiff(tmp_path / "bomb.tif", side=4096, tile=1024)  # 64 MiB declared, ~1000:1
    assert check_decompression(str(bomb)) is None  # at the floor: any ratio
    msg = check_decompression(str(bomb), floor_bytes=1 << 20)
    assert msg and "4096 x 4096 x 1 float" in msg and "(67108864 bytes)" in msg and "100:1 (a" in msg
    noisy = tmp_path / "noisy.tif"  # real-looking data compresses ~1:1
    tifffile.imwrite(noisy, np.random.default_rng(1).normal(500, 50, (512, 512)).astype(np.float32),
                     compression="zlib")
    assert check_decompression(str(noisy), floor_bytes=0) is None
    assert check_decompression(str(noisy), floor_bytes=0, max_ratio=0.5) is not None
    not_an_image = tmp_path / "x.tif"
    not_an_image.write_bytes(b"II*\x00garbage")
    assert check_decompression(str(not_an_image), floor_bytes=0) is None  # the reader says why, not this


def test_read_ticket_expires_and_is_bound_to_the_token():
    tok = "k" * 32
    ticket, expires = auth.make_ticket(tok, ttl_s=300, now=1_000_000.0)
    assert expires == 1_000_300 and ticket.startswith(f"{1_000_300:x}.")
    assert auth.ticket_ok(ticket, tok, now=1_000_299.0) and auth.ticket_ok(ticket, tok, now=1_000_300.0)
    assert not auth.ticket_ok(ticket, tok, now=1_000_301.0)  # expired
    assert not auth.ticket_ok(ticket, "j" * 32, now=1_000_000.0)  # another token (rotated)
    later = f"{1_000_900:x}.{ticket.partition('.')[2]}"  # a longer life, same MAC: forged
    assert not auth.ticket_ok(later, tok, now=1_000_000.0)
    for bad in (None, "", ".", "x.y", "f" * 65, tok, f"Bearer {ticket}"):
        assert not auth.ticket_ok(bad, tok, now=1_000_000.0)
    assert auth.ticket_in_query(f"a=1&ticket={ticket}&b=2".encode()) == ticket
    assert auth.ticket_in_query(b"tickets=1&xticket=2") is None


def test_default_workers_are_cores_minus_one_at_least_one(monkeypatch):
    from server import settings

    monkeypatch.setattr(settings.os, "sched_getaffinity", lambda pid: set(range(8)))
    assert settings.default_workers() == 7
    monkeypatch.setattr(settings.os, "sched_getaffinity", lambda pid: {0})
    assert settings.default_workers() == 1
    monkeypatch.delenv("HEIGHTCAST_WORKERS", raising=False)
    assert settings.Settings.from_env().workers == 1
    with pytest.raises(settings.SettingsError, match="--workers: 0 must be at least 1"):
        settings.Settings.from_env(workers=0)
