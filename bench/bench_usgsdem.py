"""USGS DEM read throughput: ingest.usgsdem.read against GDAL's USGSDEM driver, same file, same run.

Makes a ~3000 x 3000-post 10 m UTM DEM (NAD27 / UTM 10N) in a temporary folder: a synthetic
Float32 GTiff written with Debian's python3-gdal, then ``gdal_translate -of USGSDEM``. Times
``usgsdem.read`` (C++ kernel, and the pure-numpy path once for reference) and GDAL's
``gdal.Open(...).ReadAsArray()`` in a /usr/bin/python3 subprocess (python3-gdal lives there),
each repeated, file warm in the page cache. Checks that both read the same values.

Writes bench/results/usgsdem.json and usgsdem.png.

    .venv/bin/python bench/bench_usgsdem.py [--size 3000] [--repeats 7]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ingest import usgsdem  # noqa: E402
from ingest._usgsdem_fields import native_fill  # noqa: E402

SYSTEM_PYTHON = "/usr/bin/python3"

MAKE = r"""
import sys
import numpy as np
from osgeo import gdal, osr
n = int(sys.argv[1]); out = sys.argv[2]
y, x = np.mgrid[0:n, 0:n].astype(np.float32)
z = 500 + 300 * np.sin(x / 250.0) * np.cos(y / 310.0) + 50 * np.sin((x + y) / 37.0)
ds = gdal.GetDriverByName("GTiff").Create(out, n, n, 1, gdal.GDT_Float32)
ds.SetGeoTransform((500000, 10, 0, 4200000, 0, -10))
s = osr.SpatialReference(); s.ImportFromEPSG(26710); ds.SetProjection(s.ExportToWkt())
ds.GetRasterBand(1).WriteArray(z.astype(np.float32)); ds = None
"""

GDAL_TIME = r"""
import json, sys, time
import numpy as np
from osgeo import gdal
gdal.UseExceptions()
path, repeats, dump = sys.argv[1], int(sys.argv[2]), sys.argv[3]
times, cpu = [], []
for _ in range(repeats):
    c = time.process_time()
    t = time.perf_counter()
    ds = gdal.Open(path)
    a = ds.GetRasterBand(1).ReadAsArray()
    times.append(time.perf_counter() - t)
    cpu.append(time.process_time() - c)
    ds = None
np.save(dump, a.astype(np.float32))
print(json.dumps({"times": times, "cpu": cpu, "version": gdal.__version__}))
"""


def timed(fn, repeats: int, cpu: list[float] | None = None) -> list[float]:
    """Wall seconds per call; CPU seconds (all threads of this process) appended to ``cpu``."""
    out = []
    for _ in range(repeats):
        c = time.process_time()
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
        if cpu is not None:
            cpu.append(time.process_time() - c)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench_usgsdem_") as tmp:
        tif, dem = Path(tmp) / "src.tif", Path(tmp) / "big.dem"
        subprocess.run([SYSTEM_PYTHON, "-c", MAKE, str(args.size), str(tif)], check=True)
        subprocess.run(["gdal_translate", "-q", "-of", "USGSDEM", str(tif), str(dem)], check=True)
        size_mb = dem.stat().st_size / 1e6
        usgsdem.read(dem)  # warm the page cache and the allocator
        ours_cpu: list[float] = []
        ours = timed(lambda: usgsdem.read(dem), args.repeats, ours_cpu)
        numpy_path = timed(lambda: usgsdem.read(dem, native=False), 1)
        g = subprocess.run([SYSTEM_PYTHON, "-c", GDAL_TIME, str(dem), str(args.repeats), str(Path(tmp) / "g.npy")],
                           check=True, capture_output=True, text=True)
        gres = json.loads(g.stdout)
        ref = np.load(Path(tmp) / "g.npy")
        mine = usgsdem.read(dem).elevation
        ref[ref == -32767] = np.nan
        same = mine.shape == ref.shape and bool(np.array_equal(mine, ref, equal_nan=True))
        shape = list(mine.shape)
    med_ours, med_gdal = statistics.median(ours), statistics.median(gres["times"])
    result = {
        "file": f"synthetic {shape[0]}x{shape[1]} 10 m UTM DEM from gdal_translate -of USGSDEM",
        "file_mb": round(size_mb, 1),
        "posts": shape[0] * shape[1],
        "repeats": args.repeats,
        "ours_s": ours,
        "ours_numpy_path_s": numpy_path,
        "gdal_s": gres["times"],
        "gdal_version": gres["version"],
        "median_ours_s": med_ours,
        "median_gdal_s": med_gdal,
        "throughput_ours_mposts_s": shape[0] * shape[1] / med_ours / 1e6,
        "throughput_gdal_mposts_s": shape[0] * shape[1] / med_gdal / 1e6,
        "ratio_gdal_over_ours": med_gdal / med_ours,
        # CPU seconds per read (all threads): robust to other jobs on a shared machine
        "ours_cpu_s": ours_cpu,
        "gdal_cpu_s": gres["cpu"],
        "ratio_cpu_gdal_over_ours": statistics.median(gres["cpu"]) / statistics.median(ours_cpu),
        "native_kernel": native_fill is not None,
        "threads": os.environ.get("HEIGHTCAST_GEO_THREADS", str(os.cpu_count())),
        "same_values_as_gdal": same,
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
        # the machine is shared: a load above the core count slows the threaded kernel most
        "load_average_1min_before_after": [load0, os.getloadavg()[0]],
    }
    out = ROOT / "bench" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "usgsdem.json").write_text(json.dumps(result, indent=1))
    plot(result, out / "usgsdem.png")
    print(json.dumps({k: v for k, v in result.items() if not k.endswith("_s") or k.startswith("median")}))


def plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    labels = ["heightcast (C++ kernel)", "heightcast (numpy path)", f"GDAL {r['gdal_version']}"]
    vals = [r["median_ours_s"], statistics.median(r["ours_numpy_path_s"]), r["median_gdal_s"]]
    bars = ax.barh(labels, vals, color=["#2a7", "#8cb", "#777"])
    for b, v in zip(bars, vals):
        ax.text(v, b.get_y() + b.get_height() / 2, f" {v * 1000:.0f} ms", va="center")
    ax.set_xlabel("seconds to read (median)")
    ax.set_title(f"USGS DEM read, {r['posts'] / 1e6:.1f} M posts ({r['file_mb']} MB): "
                 f"{r['ratio_gdal_over_ours']:.1f}x GDAL wall, {r['ratio_cpu_gdal_over_ours']:.1f}x CPU\n"
                 f"(load average {r['load_average_1min_before_after'][0]:.1f} on {os.cpu_count()} cores)",
                 fontsize=9)
    ax.set_xlim(0, max(vals) * 1.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
