"""The same ingest tasks on a real dask.distributed cluster (LocalCluster over TCP) give the same
tile set as the local process pool; executor specs are parsed strictly."""
from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from ingest.executor import ExecutorError, open_executor
from ingest.pipeline import run_ingest
from ingest.samples import jacksboro_grid
from ingest.tileset import TileSet

pytestmark = pytest.mark.slow  # a dask LocalCluster and process pools


def _square(x):
    return x * x


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster  # a runtime dependency: no skipping

    c = LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                 host="127.0.0.1", dashboard_address=None)
    yield c
    c.close()


def test_dask_executor_runs_tasks(cluster):
    spec = "dask://" + cluster.scheduler_address.split("://", 1)[1]
    with open_executor(spec) as ex:
        assert [f.result() for f in [ex.submit(_square, i) for i in range(5)]] == [0, 1, 4, 9, 16]


def test_ingest_on_dask_equals_local_processes(cluster, tmp_path):
    spec = "dask://" + cluster.scheduler_address.split("://", 1)[1]
    g = jacksboro_grid()
    on_dask = TileSet(run_ingest([g], tmp_path / "dask", executor=spec))
    local = TileSet(run_ingest([g], tmp_path / "local", executor="processes:2"))
    assert on_dask.tilejson == local.tilejson
    for z in (local.minzoom, local.maxzoom):
        a, ca, _ = on_dask.mosaic(z)
        b, cb, _ = local.mosaic(z)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ca, cb)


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
