"""A real heightcast server for tests: ``heightcast serve`` in a subprocess on a free loopback port.

    with ServerProcess(tmp_path / "data") as srv:
        srv.client().get("/api/datasets")

The server runs exactly as a user starts it (``python -m server.cli serve``), so tests go through
uvicorn, real sockets, the worker processes and the SQLite file. Its log is kept beside the data
folder (``<data>.log``) and printed on a start failure.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import psutil

TOKEN = "test-token-0123456789abcdef"
REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """One server over ``data_dir``; ``env`` adds HEIGHTCAST_* variables, ``args`` serve flags."""

    def __init__(self, data_dir: Path, *, env: dict | None = None, args: tuple = (), token: str | None = TOKEN,
                 workers: int = 1, samples: bool = False):
        self.data_dir = Path(data_dir)
        self.token = token
        self.extra_env = dict(env or {})
        self.args = list(args) + ["--workers", str(workers)] + ([] if samples else ["--no-samples"])
        self.port = 0
        self.proc: subprocess.Popen | None = None
        self.log_path = self.data_dir.with_name(self.data_dir.name + ".log")

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def auth(self) -> dict:
        return {"Authorization": f"Bearer {self.token}"}

    def start(self, timeout: float = 60.0) -> "ServerProcess":
        self.port = free_port()
        env = {**os.environ, "EGL_PLATFORM": "surfaceless", "PYOPENGL_PLATFORM": "egl", **self.extra_env}
        if self.token:
            env["HEIGHTCAST_TOKEN"] = self.token
        else:
            env.pop("HEIGHTCAST_TOKEN", None)
        cmd = [sys.executable, "-m", "server.cli", "serve", "--data", str(self.data_dir), "--host", "127.0.0.1",
               "--port", str(self.port), "--log-level", "warning", *self.args]
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.log()}")
            try:
                if httpx.get(self.url + "/openapi.json", timeout=1.0).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"server did not answer within {timeout} s:\n{self.log()}")

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-6000:]
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        """Ctrl-C-like stop (SIGINT, then SIGKILL after 15 s)."""
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.kill()
        self._close_log()

    def kill(self) -> None:
        """SIGKILL the server (its workers die with it: PR_SET_PDEATHSIG)."""
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self._close_log()

    def _close_log(self) -> None:
        if getattr(self, "_log", None):
            self._log.close()
            self._log = None

    def worker_pids(self) -> list[int]:
        """The server's spawned children: its ingest workers and its upload prober."""
        out = []
        for child in psutil.Process(self.proc.pid).children(recursive=False):
            try:
                cmd = " ".join(child.cmdline())
            except psutil.Error:
                continue
            if "spawn_main" in cmd and "resource_tracker" not in cmd:
                out.append(child.pid)
        return out

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=kw.pop("timeout", 30.0), **kw)

    def upload(self, client: httpx.Client, path: Path, *, name: str | None = None) -> httpx.Response:
        params = {"filename": path.name}
        if name:
            params["name"] = name
        return client.post("/api/datasets", params=params, content=path.read_bytes(),
                           headers={**self.auth, "Content-Type": "application/octet-stream"})

    def wait_job(self, client: httpx.Client, job_id: str, *, states=("done", "failed"),
                 timeout: float = 120.0) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            job = client.get(f"/api/jobs/{job_id}", headers=self.auth).json()
            if job["state"] in states:
                return job
            time.sleep(0.1)
        raise AssertionError(f"job {job_id} not in {states} after {timeout} s: {job}\n{self.log()}")

    def __enter__(self) -> "ServerProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def decode_png(data: bytes) -> np.ndarray:
    """PNG bytes -> uint8 (H, W, C) through OpenImageIO (an independent decoder)."""
    import tempfile

    import OpenImageIO as oiio

    with tempfile.NamedTemporaryFile(suffix=".png") as f:
        f.write(data)
        f.flush()
        buf = oiio.ImageBuf(f.name)
        if buf.has_error:
            raise ValueError(f"not a PNG OpenImageIO can read: {buf.geterror()}")
        return np.asarray(buf.get_pixels(oiio.UINT8))


def terrarium_decode(rgb: np.ndarray) -> np.ndarray:
    """Terrarium RGB -> metres (R * 256 + G + B / 256 - 32768), written out here as the spec says."""
    rgb = rgb.astype(np.float64)
    return (rgb[..., 0] * 256.0 + rgb[..., 1] + rgb[..., 2] / 256.0 - 32768.0).astype(np.float32)


def write_png(path: Path, pixels: np.ndarray) -> None:
    """uint8 (H, W, C) -> PNG through OpenImageIO."""
    import OpenImageIO as oiio

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w, c = pixels.shape
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(w, h, c, oiio.UINT8))
    out.write_image(np.ascontiguousarray(pixels))
    out.close()


def bomb_geotiff(path: Path, side: int = 16384, tile: int = 1024) -> Path:
    """A deflate GeoTIFF (UTM 10N) declaring side x side float32 zeros: ~1000:1, a decompression bomb.

    Written from one pre-compressed tile repeated (tifffile takes encoded tiles), so making a 1 GiB
    raster costs a few milliseconds and about a megabyte.
    """
    import zlib

    import tifffile

    encoded = zlib.compress(bytes(tile * tile * 4), 9)
    geokeys = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 32610]
    tifffile.imwrite(path, data=(encoded for _ in range((side // tile) ** 2)), shape=(side, side),
                     dtype="float32", tile=(tile, tile), compression="zlib", photometric="minisblack",
                     extratags=[(33550, "d", 3, (1.0, 1.0, 0.0), True),
                                (33922, "d", 6, (0.0, 0.0, 0.0, 500000.0, 4200000.0, 0.0), True),
                                (34735, "H", len(geokeys), geokeys, True)])
    return path


def bomb_png(path: Path, side: int = 8192) -> Path:
    """A 16-bit grey PNG of side x side zeros, its IDAT one zlib stream (~1000:1), written by hand."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    row = bytes(1 + 2 * side)  # filter byte 0, then the samples
    z = zlib.compressobj(1)
    idat = b"".join(z.compress(row) for _ in range(side)) + z.flush()
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 16, 0, 0, 0, 0))
                     + chunk(b"IDAT", idat) + chunk(b"IEND", b""))
    return path
