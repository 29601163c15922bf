"""``heightcast ingest`` / ``heightcast info`` as a user runs them: real files, real processes."""
from __future__ import annotations

import json
import os
import pty
import re
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest

from ingest.colour import RAMPS
from ingest.tileset import TileSet, write_png
from ingest.usgsdem import DemFormatError, header_dict, read


def heightcast(*args: str, **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True,
                          timeout=300, **kw)


def test_ingest_two_files_logs_one_line_per_step(usgsdem_dir, tmp_path):
    out = tmp_path / "sf"
    r = heightcast("ingest", str(usgsdem_dir / "San_Fran_North.dem"), str(usgsdem_dir / "San_Fran_North_unblocked.dem"),
                   "--out", str(out), "--name", "sf", "--ramp", "viridis", "--executor", "threads:2")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(out)
    lines = r.stderr.strip().splitlines()
    steps = [ln.split("] ", 1)[1].split(":", 1)[0] for ln in lines]
    assert steps == ["read", "plan", "tiles", "pyramid", "write", "done"], lines
    ts = TileSet(out)
    assert ts.tilejson["name"] == "sf" and (ts.minzoom, ts.maxzoom) == (10, 13)
    assert ts.metadata["colour"]["ramp"] == "viridis" and len(ts.metadata["source"]) == 2
    h, _, _ = ts.mosaic(13)
    assert 0 <= np.nanmin(h) and np.nanmax(h) <= 343.01


@pytest.mark.slow
def test_bad_input_exits_2_with_one_line(usgsdem_dir, tmp_path):
    for bad in [usgsdem_dir / "fema06-140cm_2995441b_truncated.dem", tmp_path / "missing.dem"]:
        r = heightcast("ingest", str(bad), "--out", str(tmp_path / "x"))
        assert r.returncode == 2, r.stderr
        err = [ln for ln in r.stderr.splitlines() if ln.startswith("heightcast ingest:")]
        assert len(err) == 1 and bad.name in err[0], r.stderr
        assert "Traceback" not in r.stderr
    r = heightcast("ingest", str(usgsdem_dir / "San_Fran_North.dem"), "--out", str(tmp_path / "y"), "--ramp", "nope")
    assert r.returncode == 2 and "unknown colour ramp 'nope'" in r.stderr
    r = heightcast("ingest", str(usgsdem_dir / "San_Fran_North.dem"), "--out", str(tmp_path / "z"),
                   "--executor", "warp-drive")
    assert r.returncode == 2 and "unknown executor 'warp-drive'" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_progress_bar_on_a_terminal(usgsdem_dir, tmp_path):
    """On a TTY: a tqdm bar with tiles done/total and a rate."""
    pid, fd = pty.fork()
    if pid == 0:  # child: stdout/stderr are the pty
        os.execv(sys.executable, [sys.executable, "-m", "server.cli", "ingest", str(usgsdem_dir / "San_Fran_North.dem"),
                                  "--out", str(tmp_path / "tty"), "--executor", "threads:2"])
    chunks = []
    while True:
        try:
            data = os.read(fd, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    _, status = os.waitpid(pid, 0)
    text = b"".join(chunks).decode(errors="replace")
    assert os.waitstatus_to_exitcode(status) == 0, text
    assert "tile/s" in text or "s/tile" in text, text
    assert "/29" in text, text  # 29 tiles: z10-13 of San Francisco North
    assert re.search(r"\d\d:\d\d<\d\d:\d\d", text), text  # elapsed<time left


def test_ingest_help_documents_the_datum_approximations():
    r = heightcast("ingest", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert "3-parameter geocentric shift" in text and "NAD83 is taken as WGS84" in text
    assert f"colour ramp: {', '.join(RAMPS)} (default terrain" in text


def test_info_prints_header_json(usgsdem_dir):
    r = heightcast("info", str(usgsdem_dir / "San_Fran_North.dem"))
    assert r.returncode == 0, r.stderr
    h = json.loads(r.stdout)
    assert h["format"] == "usgsdem" and h["zone"] == 10 and h["rows"] == 466 and h["cols"] == 370
    r = heightcast("info", str(usgsdem_dir / "nope.dem"))
    assert r.returncode == 2 and "not found" in r.stderr


@pytest.mark.slow
def test_ingest_heightmap_image_with_extent(tmp_path):
    img = (np.linspace(0, 60000, 64 * 64).reshape(64, 64)).astype(np.uint16)
    spec = oiio.ImageSpec(64, 64, 1, "uint16")
    o = oiio.ImageOutput.create(str(tmp_path / "h.png"))
    o.open(str(tmp_path / "h.png"), spec)
    o.write_image(img)
    o.close()
    r = heightcast("ingest", str(tmp_path / "h.png"), "--out", str(tmp_path / "img"), "--extent", "7.0,46.0,7.1,46.1",
                   "--extent-crs", "4326", "--height-scale", "0.05", "--executor", "serial")
    assert r.returncode == 0, r.stderr
    ts = TileSet(tmp_path / "img")
    w, s, e, n = ts.tilejson["bounds"]
    assert abs(w - 7.0) < 1e-6 and abs(n - 46.1) < 1e-6
    h, _, _ = ts.mosaic(ts.maxzoom)
    assert np.nanmax(h) <= 3000.01 and np.nanmin(h) >= -0.01
    r = heightcast("ingest", str(tmp_path / "h.png"), "--out", str(tmp_path / "img2"))
    assert r.returncode == 2 and "extent" in r.stderr


@pytest.mark.slow
def test_info_on_damaged_profiles_prints_the_a_record_with_a_note(usgsdem_dir, tmp_path):
    """Profiles damaged, A record intact: ``info`` falls back to the header alone (exit 0, a note
    naming the data error); every A-record field equals the intact file's. A bad A record: exit 2
    with one line."""
    src = usgsdem_dir / "San_Fran_North.dem"
    data = bytearray(src.read_bytes())
    data[1024 + 300:1024 + 306] = b"  X?Y!"  # inside profile 1's elevations
    bad = tmp_path / "damaged.dem"
    bad.write_bytes(bytes(data))
    try:
        read(bad)
        raise AssertionError("the damaged file should not read")
    except DemFormatError:
        pass
    r = heightcast("info", str(bad))
    assert r.returncode == 0, r.stderr
    h = json.loads(r.stdout)
    assert "could not be read" in h["note"] and "damaged.dem" in h["note"]
    full = json.loads(json.dumps(header_dict(read(src)), default=str))
    for key in ("name", "zone", "planimetric_system", "projection_params", "corners", "resolution",
                "profile_count", "elevation_min", "elevation_max", "horizontal_datum", "horizontal_datum_name",
                "epsg", "vertical_datum_name", "ground_units_name", "data_start", "layout"):
        assert h[key] == full[key], key
    # the real truncated FEMA file: GDAL refuses it, its header is still there
    r = heightcast("info", str(usgsdem_dir / "fema06-140cm_2995441b_truncated.dem"))
    assert r.returncode == 0, r.stderr
    h = json.loads(r.stdout)
    assert h["name"] == "u299544_1_a" and h["zone"] == 15 and "file ends inside profile 1" in h["note"]
    # an A record cut short: nothing to print
    short = tmp_path / "short.dem"
    short.write_bytes(src.read_bytes()[:300])
    r = heightcast("info", str(short))
    assert r.returncode == 2 and r.stdout == ""
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and "short.dem" in err[0] and "Traceback" not in r.stderr, r.stderr
