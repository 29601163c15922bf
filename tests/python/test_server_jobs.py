"""Job supervision over a real server: a killed worker, a hung job (timeout), a server restart,
and the Server-Sent Events stream.

Jobs here are the supervisor's own ``test`` kind (it only sleeps, through the test-delay hook),
queued straight into the server's SQLite catalogue from this process, as an upload would queue
one; the upload path itself is covered in test_server_ingest.py. What is under test is the real
supervisor in the real server process: its worker processes, pipes, timeouts and recovery.
"""
from __future__ import annotations

import json
import os
import signal
import time

import httpx
import pytest

from server.catalogue import Catalogue
from tests.python.server_harness import ServerProcess
from tests.python.test_server_http import make_tileset


def queue_test_job(srv: ServerProcess) -> str:
    return Catalogue(srv.data_dir / "catalogue.sqlite").add_job("test")


def wait_state(srv, client, job_id, states, timeout=30.0):
    return srv.wait_job(client, job_id, states=states, timeout=timeout)


@pytest.fixture(scope="module")
def slow(tmp_path_factory):
    root = tmp_path_factory.mktemp("srv_c")
    make_tileset(root / "data" / "samples" / "handmade")
    srv = ServerProcess(root / "data", env={"HEIGHTCAST_TEST_JOB_DELAY_S": "30"}).start()
    yield srv
    srv.stop()


def test_killed_worker_fails_its_job_and_the_server_keeps_serving(slow):
    with slow.client() as c:
        job_id = queue_test_job(slow)
        wait_state(slow, c, job_id, ("running",))
        pid = Catalogue(slow.data_dir / "catalogue.sqlite").job(job_id).worker_pid
        assert pid in slow.worker_pids()
        os.kill(pid, signal.SIGKILL)
        job = wait_state(slow, c, job_id, ("done", "failed"))
        assert job["state"] == "failed" and "killed by SIGKILL" in job["error"], job
        assert c.get("/api/datasets").status_code == 200
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(slow.worker_pids()) < 2:  # the worker and the prober
            time.sleep(0.1)
        assert len(slow.worker_pids()) == 2 and pid not in slow.worker_pids()  # replaced


def test_restart_requeues_the_running_job_and_keeps_the_catalogue(slow):
    with slow.client() as c:
        before = c.get("/api/datasets").json()
        job_id = queue_test_job(slow)
        wait_state(slow, c, job_id, ("running",))
        old_workers = slow.worker_pids()
    slow.kill()  # SIGKILL: no shutdown code runs
    time.sleep(0.5)
    assert not any(_alive(p) for p in old_workers)  # workers died with the server
    slow.extra_env["HEIGHTCAST_TEST_JOB_DELAY_S"] = "0"
    slow.start()
    with slow.client() as c:
        job = wait_state(slow, c, job_id, ("done", "failed"))
        assert job["state"] == "done" and job["attempts"] == 2, job
        after = c.get("/api/datasets").json()
        assert [(d["id"], d["state"]) for d in after] == [(d["id"], d["state"]) for d in before]
        ds = after[0]
        assert c.get(f"/api/datasets/{ds['id']}/height/1/1/1.png").status_code == 200


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purposes
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture(scope="module")
def hung(tmp_path_factory):
    root = tmp_path_factory.mktemp("srv_d")
    env = {"HEIGHTCAST_TEST_JOB_DELAY_S": "60", "HEIGHTCAST_JOB_TIMEOUT_S": "2"}
    with ServerProcess(root / "data", env=env) as srv:
        yield srv


def test_hung_job_times_out_and_events_stream_until_it_fails(hung):
    job_id = queue_test_job(hung)
    events = []
    t0 = time.monotonic()
    with httpx.stream("GET", f"{hung.url}/api/jobs/{job_id}/events", timeout=30) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("data: "):
                events.append(json.loads(line[6:]))
    elapsed = time.monotonic() - t0
    states = [e["state"] for e in events]
    assert states[-1] == "failed" and "running" in states, states
    assert "timed out after 2 s" in events[-1]["error"]
    assert 1.5 < elapsed < 20
    assert httpx.get(f"{hung.url}/api/datasets").status_code == 200
    assert httpx.get(f"{hung.url}/api/jobs/{job_id}").json()["state"] == "failed"


def test_unknown_job_is_404(hung):
    assert httpx.get(f"{hung.url}/api/jobs/0123456789abcdef").status_code == 404
    assert httpx.get(f"{hung.url}/api/jobs/0123456789abcdef/events").status_code == 404
    assert httpx.get(f"{hung.url}/api/jobs/nope").status_code == 404


def test_restart_fails_a_job_out_of_attempts_with_the_reason(tmp_path):
    srv = ServerProcess(tmp_path / "data", env={"HEIGHTCAST_TEST_JOB_DELAY_S": "30", "HEIGHTCAST_MAX_ATTEMPTS": "1"})
    srv.start()
    try:
        job_id = queue_test_job(srv)
        with srv.client() as c:
            wait_state(srv, c, job_id, ("running",))
        srv.kill()
        srv.start()
        with srv.client() as c:
            job = c.get(f"/api/jobs/{job_id}").json()
        assert job["state"] == "failed" and "server restarted while the job was running" in job["error"], job
    finally:
        srv.stop()


def test_worker_over_the_memory_bound_is_killed_and_its_job_failed(tmp_path):
    env = {"HEIGHTCAST_TEST_JOB_DELAY_S": "30", "HEIGHTCAST_WORKER_MAX_RSS_BYTES": str(20 << 20)}
    with ServerProcess(tmp_path / "data", env=env) as srv:  # a worker with numpy loaded is > 20 MiB
        job_id = queue_test_job(srv)
        with srv.client() as c:
            job = wait_state(srv, c, job_id, ("done", "failed"))
            assert job["state"] == "failed" and "more than the limit of 20971520 bytes" in job["error"], job
            assert c.get("/api/datasets").status_code == 200
