"""The same ingest tasks on a real dask.distributed cluster (LocalCluster over TCP) give the same
tile set as the local process pool; on a cluster of worker processes the tasks carry paths and
windows (a few hundred bytes), never arrays, and the driver's memory does not follow the input;
executor specs are parsed strictly."""
from __future__ import annotations

import multiprocessing as mp
import pickle
import tracemalloc
from concurrent.futures import Executor, ProcessPoolExecutor

import numpy as np
import pytest

from ingest.executor import ExecutorError, open_executor
from ingest.pipeline import BlockTask, SourceWindow, run_ingest
from ingest.samples import jacksboro_grid
from ingest.tileset import TileSet

pytestmark = pytest.mark.slow  # a dask LocalCluster and process pools


def _square(x):
    return x * x


def _local_cluster(**workers):
    """A dask LocalCluster over TCP on loopback (``distributed`` is a runtime dependency: no skipping)."""
    from distributed import LocalCluster

    return LocalCluster(protocol="tcp", host="127.0.0.1", dashboard_address=None, **workers)


def _spec(cluster) -> str:
    """The ``--executor`` value that reaches ``cluster``'s scheduler."""
    return "dask://" + cluster.scheduler_address.split("://", 1)[1]


@pytest.fixture(scope="module")
def cluster():
    with _local_cluster(n_workers=1, threads_per_worker=2, processes=False) as c:
        yield c


def test_dask_executor_runs_tasks(cluster):
    spec = _spec(cluster)
    with open_executor(spec) as ex:
        assert [f.result() for f in [ex.submit(_square, i) for i in range(5)]] == [0, 1, 4, 9, 16]


def test_ingest_on_dask_equals_local_processes(cluster, tmp_path):
    spec = _spec(cluster)
    g = jacksboro_grid()
    on_dask = TileSet(run_ingest([g], tmp_path / "dask", executor=spec))
    local = TileSet(run_ingest([g], tmp_path / "local", executor="processes:2"))
    assert on_dask.tilejson == local.tilejson
    for z in (local.minzoom, local.maxzoom):
        a, ca, _ = on_dask.mosaic(z)
        b, cb, _ = local.mosaic(z)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ca, cb)


@pytest.fixture(scope="module")
def process_cluster():
    """Two worker processes (one thread each): every task is pickled to another interpreter."""
    with _local_cluster(n_workers=2, threads_per_worker=1, processes=True) as c:
        yield c


class _Recording(Executor):
    """A real executor in front of another that keeps what each submitted task pickles to."""

    def __init__(self, inner: Executor):
        self.inner, self.sizes, self.tasks = inner, [], []
        self._client = getattr(inner, "_client", None)  # max_in_flight asks the scheduler

    def submit(self, fn, /, *args, **kwargs):
        self.sizes.append(len(pickle.dumps((fn, args, kwargs))))
        self.tasks += [a for a in args if isinstance(a, BlockTask)]
        return self.inner.submit(fn, *args, **kwargs)


def _assert_same_sets(a: TileSet, b: TileSet) -> None:
    assert a.tilejson == b.tilejson
    for z in range(b.minzoom, b.maxzoom + 1):
        ha, ca, _ = a.mosaic(z)
        hb, cb, _ = b.mosaic(z)
        np.testing.assert_array_equal(ha, hb, err_msg=f"z{z}")
        np.testing.assert_array_equal(ca, cb, err_msg=f"z{z}")


def test_workers_read_their_own_windows_and_tiles_equal_local(process_cluster, usgsdem_dir, tmp_path):
    """A mosaic of a real USGS DEM and a generated 3DEP-like GeoTIFF (3,000^2 float32, 36 MB of
    samples) on two dask worker processes: the same tiles as the local pool, every task under
    2 KB pickled (block tasks name the files and windows), and the driver allocates far less than
    the source grid."""
    from tests.python.test_ingest_memory import write_large_3dep

    tif = write_large_3dep(tmp_path / "big.tif", 3000)
    inputs = [tif, usgsdem_dir / "San_Fran_North.dem"]
    spec = _spec(process_cluster)
    with open_executor(spec) as ex:
        rec = _Recording(ex)
        tracemalloc.start()
        try:
            on_dask = TileSet(run_ingest(inputs, tmp_path / "dask", executor=rec))
            _, driver_peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    local = TileSet(run_ingest(inputs, tmp_path / "local", executor="processes:2"))
    _assert_same_sets(on_dask, local)
    print(f"dask: {len(rec.sizes)} tasks, largest {max(rec.sizes)} bytes pickled, driver peak {driver_peak / 1e6:.1f} MB")
    assert len(rec.tasks) > 10 and len(rec.sizes) > len(rec.tasks)  # block tasks and statistics tasks
    assert max(rec.sizes) < 2048, max(rec.sizes)
    assert all(isinstance(w, SourceWindow) for t in rec.tasks for w in t.grids)
    assert {w.src.source for t in rec.tasks for w in t.grids} == {str(p) for p in inputs}
    # 36 MB of samples in the GeoTIFF alone; the driver's own numpy and Python allocations peak
    # at a few tiles' worth (the lower zooms and the planning), whatever the input size.
    assert driver_peak < 16e6, driver_peak


@pytest.mark.parametrize("spec", ["gpu", "threads:0", "processes:x"])
def test_bad_executor_spec_is_an_ingest_error(spec):
    with pytest.raises(ExecutorError, match="executor|worker count"):
        with open_executor(spec):
            pass


def test_unreachable_scheduler_is_an_ingest_error():
    with pytest.raises(ExecutorError, match="cannot reach dask scheduler tcp://127.0.0.1:9"):
        with open_executor("dask://127.0.0.1:9", connect_timeout=1):
            pass


def _executor_kind(q):
    with open_executor(None) as ex:
        q.put((type(ex).__name__, ex.submit(_square, 7).result()))


def test_local_inside_a_daemonic_worker_falls_back_to_threads():
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_executor_kind, args=(q,), daemon=True)
    p.start()
    kind, value = q.get(timeout=60)
    p.join(30)
    assert (kind, value) == ("ThreadPoolExecutor", 49)


def test_local_default_is_a_process_pool():
    with open_executor(None) as ex:
        assert isinstance(ex, ProcessPoolExecutor)
        assert ex.submit(_square, 3).result() == 9
