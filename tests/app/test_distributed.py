"""More than one machine (app.distributed, app.worker_cli): API replicas and workers over one
PostgreSQL, jobs carried by procrastinate; a killed worker's job is run by another and stored
once; a job cancelled on one API process stops on the worker running it.

The processes are real ones (``python3 -m app.cli serve`` / ``worker``) on a throw-away cluster
(tests/app/pg.py); skipped, saying why, without the PostgreSQL server binaries or psycopg."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import pytest

from core.robot import load_example

from .helpers import jig_measurements
from .pg import postgres_cluster

ROOT = Path(__file__).resolve().parents[2]
ASYNC = {"Prefer": "respond-async"}
FINAL = {"done", "failed", "cancelled"}
#: The acceptance figures: 50 jobs, of which some calibrations (the rest small selections).
N_JOBS, N_CALIBRATIONS = 50, 6
#: Seconds without heartbeat before a worker's jobs are retried (kept short for the test).
STALLED_AFTER_S = 3
#: The job (by submission order) that runs for SLOW_JOB_S seconds; its worker is killed.
SLOW_JOB, SLOW_JOB_S = 10, 6.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_ready(client: httpx.Client, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if client.get("/readyz").status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"{client.base_url} never became ready")


def _libpq(url: str) -> str:
    from app.distributed import libpq_url

    return libpq_url(url)


def _sql(url: str, query: str, *args: object) -> list[tuple]:
    import psycopg

    with psycopg.connect(_libpq(url), autocommit=True) as connection:
        return connection.execute(query, args or None).fetchall()


class Cluster:
    """2 ``observa serve`` on two ports and 2 ``observa worker``, one PostgreSQL store."""

    def __init__(self, url: str, logs: Path) -> None:
        self.url = url
        self.logs = logs
        self.env = {
            **os.environ,
            "OBSERVA_DATABASE_URL": url,
            "OBSERVA_QUEUE": "procrastinate",
            "OBSERVA_STALLED_AFTER_S": str(STALLED_AFTER_S),
            "OBSERVA_MAX_QUEUED": str(4 * N_JOBS),
            "OBSERVA_SHUTDOWN_GRACE_S": "2",
            "PYTHONPATH": str(ROOT),
        }
        self.apis: list[subprocess.Popen] = []
        self.clients: list[httpx.Client] = []
        self.workers: dict[str, subprocess.Popen] = {}
        self.worker_ids: dict[int, str] = {}  # procrastinate's worker id -> name

    def _start(self, args: list[str], log: str, **env: str) -> subprocess.Popen:
        out = open(self.logs / log, "wb")  # noqa: SIM115 - closed with the process
        return subprocess.Popen(
            [sys.executable, "-m", "app.cli", *args],
            cwd=ROOT,
            env={**self.env, **env},
            stdout=out,
            stderr=subprocess.STDOUT,
        )

    def start_api(self) -> httpx.Client:
        port = _free_port()
        # API processes run no jobs: their engine (synchronous calls only) in threads.
        args = ["serve", "--port", str(port), "--log-level", "warning"]
        self.apis.append(self._start(args, f"api-{port}.log", OBSERVA_ENGINE_PROCESSES="0"))
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60)
        self.clients.append(client)
        return client

    def start_worker(self, name: str) -> None:
        """Start a worker and wait for it to register (so its procrastinate id is known)."""
        args = ["worker", "--name", name, "--log-level", "info"]
        self.workers[name] = self._start(args, f"{name}.log", OBSERVA_ENGINE_WORKERS="1")
        self.wait_workers(sum(p.poll() is None for p in self.workers.values()))
        (latest,) = _sql(self.url, "SELECT max(id) FROM procrastinate_workers")[0]
        self.worker_ids[int(latest)] = name

    def worker_running(self, job_id: str, timeout: float = 90.0) -> str:
        """The name of the worker running job ``job_id`` (waits for it to start)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rows = _sql(
                self.url,
                "SELECT worker_id FROM procrastinate_jobs"
                " WHERE status = 'doing' AND args->>'job_id' = %s",
                job_id,
            )
            if rows and rows[0][0] is not None:
                return self.worker_ids[int(rows[0][0])]
            time.sleep(0.05)
        raise AssertionError(f"job {job_id} never started; logs in {self.logs}")

    def live_workers(self) -> int:
        """Workers registered with a fresh heartbeat (procrastinate_workers)."""
        rows = _sql(
            self.url,
            "SELECT count(*) FROM procrastinate_workers"
            " WHERE last_heartbeat > now() - make_interval(secs => %s)",
            STALLED_AFTER_S,
        )
        return int(rows[0][0])

    def wait_workers(self, count: int, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if self.live_workers() >= count:
                    return
            except Exception:  # noqa: BLE001 - the schema is created by the first process
                pass
            time.sleep(0.2)
        raise AssertionError(f"fewer than {count} workers registered; logs in {self.logs}")

    def stop(self) -> None:
        processes = [*self.apis, *self.workers.values()]
        for process in processes:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in processes:
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        for client in self.clients:
            client.close()


@pytest.fixture(scope="module")
def cluster():
    pytest.importorskip("procrastinate", reason="procrastinate not installed ('.[postgres]')")
    with postgres_cluster() as url:
        logs = Path(tempfile.mkdtemp(prefix="observa-distributed-"))
        running = Cluster(url, logs)
        try:
            running.start_api()
            running.start_api()
            for client in running.clients:  # the first one creates the schemas
                _wait_ready(client)
            running.start_worker("w1")
            running.start_worker("w2")
            yield running
        finally:
            running.stop()


def _wait_jobs(client: httpx.Client, ids: list[str], timeout: float) -> dict[str, dict]:
    deadline = time.monotonic() + timeout
    jobs: dict[str, dict] = {}
    while time.monotonic() < deadline:
        for job_id in ids:
            if job_id not in jobs or jobs[job_id]["status"] not in FINAL:
                jobs[job_id] = client.get(f"/v1/jobs/{job_id}").json()
        if all(job["status"] in FINAL for job in jobs.values()):
            return jobs
        time.sleep(0.25)
    pending = {i: j["status"] for i, j in jobs.items() if j["status"] not in FINAL}
    raise AssertionError(f"jobs not finished: {pending}")


def _wait_task(url: str, job_id: str, status: str, timeout: float = 20.0) -> None:
    """Wait until the procrastinate task of ``job_id`` has ``status``."""
    query = "SELECT status FROM procrastinate_jobs WHERE args->>'job_id' = %s"
    deadline = time.monotonic() + timeout
    while (found := _sql(url, query, job_id)) != [(status,)]:
        assert time.monotonic() < deadline, found
        time.sleep(0.1)


def _submit(client: httpx.Client, path: str, body: dict) -> str:
    r = client.post(path, json=body, headers=ASYNC)
    assert r.status_code == 202, r.text
    return r.json()["id"]


def test_a_job_cancelled_on_one_api_stops_on_the_worker_running_it(cluster) -> None:
    a, b = cluster.clients
    poses = a.post(
        "/v1/candidates", json={"robot_id": "seed", "count": 30, "measure": "pose", "seed": 4}
    ).json()["candidates"]
    # The measuring-order solver runs to its time limit: a job of about 30 s.
    body = {
        "robot_id": "seed",
        "candidates": poses,
        "count": 8,
        "method": "greedy",
        "order": {"time_limit_s": 30},
    }
    job_id = _submit(b, "/v1/selections", body)
    cluster.worker_running(job_id)
    time.sleep(1.0)  # inside the engine
    t0 = time.monotonic()
    job = a.delete(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "cancelled", job
    # Stopped on the worker within about a second (3 s allowed on a loaded CI machine).
    assert time.monotonic() - t0 < 3.0
    # procrastinate records its task's end just after the row says cancelled
    _wait_task(cluster.url, job_id, "aborted")
    time.sleep(1.0)
    assert b.get(f"/v1/jobs/{job_id}").json()["status"] == "cancelled"
    assert a.get(f"/v1/selections/{job_id}").status_code == 404  # nothing stored
    cluster.wait_workers(2, timeout=10)  # the worker is free again


def test_fifty_jobs_two_apis_two_workers_one_killed_every_job_done_once(cluster) -> None:
    a, b = cluster.clients
    poses = a.post(
        "/v1/candidates", json={"robot_id": "seed", "count": 30, "measure": "pose", "seed": 1}
    ).json()["candidates"]
    jig = a.post(
        "/v1/candidates",
        json={"robot_id": "seed", "count": 30, "measure": "position", "seed": 3},
    ).json()["candidates"]
    measurements = jig_measurements(jig, 0.0, seed=1)
    kinds: dict[str, str] = {}
    slow = ""
    for k in range(N_JOBS):
        client = (a, b)[k % 2]
        if k % (N_JOBS // N_CALIBRATIONS) == 1 and k < N_CALIBRATIONS * (N_JOBS // N_CALIBRATIONS):
            body = {"robot_id": "seed", "measurements": measurements, "name": f"cal {k}"}
            kinds[_submit(client, "/v1/calibrations", body)] = "calibration"
            continue
        # Small selections (~0.1 s of engine each); one of about SLOW_JOB_S, the one whose
        # worker is killed in the middle of it.
        order = {"time_limit_s": SLOW_JOB_S if k == SLOW_JOB else 0.05}
        body = {
            "robot_id": "seed",
            "candidates": poses,
            "count": 6 + k % 4,
            "method": "greedy",
            "order": order,
        }
        job_id = _submit(client, "/v1/selections", body)
        kinds[job_id] = "selection"
        slow = job_id if k == SLOW_JOB else slow
    assert list(kinds.values()).count("calibration") == N_CALIBRATIONS
    ids = list(kinds)
    # Either API process reports the depth of the one queue, read from the database.
    depth = [c.get("/readyz").json()["queue"] for c in (a, b)]
    assert all(d["jobs_queued"] + d["load"] > 0 for d in depth), depth

    # SIGKILL the worker running the slow job, in the middle of it.
    name = cluster.worker_running(slow)
    time.sleep(1.0)
    victim = cluster.workers[name]
    victim.send_signal(signal.SIGKILL)
    victim.wait(timeout=10)
    killed_at = time.monotonic()

    try:
        jobs = _wait_jobs(b, ids, timeout=240)
    except AssertionError:
        rows = _sql(
            cluster.url,
            "SELECT id, status, attempts, worker_id, args->>'job_id' FROM procrastinate_jobs"
            " WHERE status NOT IN ('succeeded')",
        )
        raise AssertionError(f"{rows}\nlogs in {cluster.logs}") from None
    assert {job_id: job["status"] for job_id, job in jobs.items()} == dict.fromkeys(ids, "done")
    # The killed worker's job was run again (a retry) by the other worker, after the heartbeat
    # went stale, and is done.
    # (procrastinate counts an attempt when a run ends, and when a stalled job is retried; it
    # records a run's end just after the job's row says done.)
    deadline = time.monotonic() + 20
    active = "SELECT count(*) FROM procrastinate_jobs WHERE status IN ('todo', 'doing')"
    while _sql(cluster.url, active) != [(0,)]:
        assert time.monotonic() < deadline
        time.sleep(0.1)
    retried = _sql(cluster.url, "SELECT args->>'job_id' FROM procrastinate_jobs WHERE attempts > 1")
    assert retried == [(slow,)]
    assert time.monotonic() - killed_at >= STALLED_AFTER_S
    # Stored exactly once: one resource per job, under the job's id, and nothing else.
    for table, kind in (("selections", "selection"), ("calibrations", "calibration")):
        stored = sorted(row[0] for row in _sql(cluster.url, f"SELECT id FROM {table}"))
        assert stored == sorted(i for i in ids if kinds[i] == kind)
    robots = sorted(
        r[0] for r in _sql(cluster.url, "SELECT id FROM robots WHERE source = 'calibration'")
    )
    assert robots == sorted(f"cal-{i}" for i in ids if kinds[i] == "calibration")
    # Every result readable from either API process, the same as the job's result.
    for job_id, job in jobs.items():
        assert job["result_url"] == f"/v1/{kinds[job_id]}s/{job_id}"
        for client in (a, b):
            assert client.get(job["result_url"]).json() == job["result"]
    robot = a.get(f"/v1/robots/cal-{next(i for i in ids if kinds[i] == 'calibration')}").json()
    assert len(robot["joints"]) == len(load_example("seed").to_dict()["joints"])


def test_a_worker_stopped_with_sigterm_hands_its_job_to_another(cluster) -> None:
    """SIGTERM: the worker takes no new job, gives its running one OBSERVA_SHUTDOWN_GRACE_S (2 s
    here), then stops it and queues it again; another worker runs it to the end, stored once."""
    a, _ = cluster.clients
    cluster.start_worker("w3")
    poses = a.post(
        "/v1/candidates", json={"robot_id": "seed", "count": 30, "measure": "pose", "seed": 5}
    ).json()["candidates"]
    body = {
        "robot_id": "seed",
        "candidates": poses,
        "count": 7,
        "method": "greedy",
        "order": {"time_limit_s": SLOW_JOB_S},
    }
    job_id = _submit(a, "/v1/selections", body)
    name = cluster.worker_running(job_id)
    cluster.workers[name].send_signal(signal.SIGTERM)
    assert cluster.workers[name].wait(timeout=30) == 0
    (job,) = _wait_jobs(a, [job_id], timeout=120).values()
    assert job["status"] == "done", job
    assert [r[0] for r in _sql(cluster.url, "SELECT id FROM selections WHERE id = %s", job_id)] == [
        job_id
    ]
    query = "SELECT status FROM procrastinate_jobs WHERE args->>'job_id' = %s ORDER BY id"
    deadline = time.monotonic() + 20
    while (runs := _sql(cluster.url, query, job_id)) != [("aborted",), ("succeeded",)]:
        assert time.monotonic() < deadline, runs
        time.sleep(0.1)


def test_a_job_cancelled_after_its_worker_died_is_not_run_again(cluster) -> None:
    a, b = cluster.clients
    cluster.start_worker("w4")  # someone left to sweep
    poses = a.post(
        "/v1/candidates", json={"robot_id": "seed", "count": 30, "measure": "pose", "seed": 6}
    ).json()["candidates"]
    body = {
        "robot_id": "seed",
        "candidates": poses,
        "count": 7,
        "method": "greedy",
        "order": {"time_limit_s": SLOW_JOB_S},
    }
    job_id = _submit(a, "/v1/selections", body)
    name = cluster.worker_running(job_id)
    cluster.workers[name].send_signal(signal.SIGKILL)
    cluster.workers[name].wait(timeout=10)
    b.delete(f"/v1/jobs/{job_id}")  # no live worker runs it: recorded when it is swept
    (job,) = _wait_jobs(a, [job_id], timeout=60).values()
    assert job["status"] == "cancelled", job
    assert a.get(f"/v1/selections/{job_id}").status_code == 404
    _wait_task(cluster.url, job_id, "failed")


# ---------------------------------------------------------------- without PostgreSQL


def test_the_queue_setting_is_checked(make_client, capsys, monkeypatch) -> None:
    from app.settings import Settings, SettingsError

    with pytest.raises(SettingsError, match="OBSERVA_QUEUE"):
        Settings.from_env({"OBSERVA_QUEUE": "celery"})
    assert Settings.from_env({"OBSERVA_QUEUE": "Procrastinate"}).queue == "procrastinate"
    assert Settings.from_env({}).queue == "local"  # the embedded default
    with pytest.raises(SettingsError, match="OBSERVA_STALLED_AFTER_S"):
        Settings.from_env({"OBSERVA_STALLED_AFTER_S": "0"})
    # procrastinate on SQLite: a clear error at start, naming the setting to change
    with pytest.raises(SettingsError, match="OBSERVA_DATABASE_URL"):
        make_client(queue="procrastinate")
    from app.cli import main

    monkeypatch.setenv("OBSERVA_QUEUE", "local")
    assert main(["worker"]) == 2
    assert "OBSERVA_QUEUE=procrastinate" in capsys.readouterr().err


def test_a_result_id_stored_twice_keeps_the_first(tmp_path) -> None:
    from app.db import Store

    store = Store.open(f"sqlite:///{tmp_path / 's.db'}")
    store.put_result("selection", "job-1", {"a": 1}, {"id": "job-1", "n": 1})
    store.put_result("selection", "job-1", {"a": 1}, {"id": "job-1", "n": 2})
    assert store.get_result("selection", "job-1") == {"id": "job-1", "n": 1}
    assert [r["id"] for r in store.list_results("selection")] == ["job-1"]
    store.close()


def test_a_job_whose_worker_died_after_storing_is_done_from_the_stored_result(
    make_client, monkeypatch
) -> None:
    """A run that stored its selection and died before recording the job's outcome: the next
    run (another worker's retry) finishes the job from the stored selection, with no second
    selection and no second engine call."""
    import app.routers.selections as selections
    from app.job_store import JobStore
    from app.jobs import execute

    calls: list[int] = []
    real_select = selections.select_poses

    def counted(*args, **kwargs):
        calls.append(1)
        return real_select(*args, **kwargs)

    monkeypatch.setattr(selections, "select_poses", counted)
    real_finish = JobStore.finish
    died = threading.Event()

    def finish_or_die(self, job_id, status, **kwargs):
        if status == "done" and not died.is_set():
            died.set()  # the process is gone: the outcome is never written
            return
        real_finish(self, job_id, status, **kwargs)

    monkeypatch.setattr(JobStore, "finish", finish_or_die)
    client = make_client()
    cands = client.post(
        "/v1/candidates", json={"robot_id": "seed", "count": 30, "measure": "pose", "seed": 1}
    ).json()["candidates"]
    body = {"robot_id": "seed", "candidates": cands, "count": 6, "method": "greedy"}
    job_id = _submit(client, "/v1/selections", body)
    assert died.wait(30)
    stored = client.get(f"/v1/selections/{job_id}").json()  # stored under the job's id
    assert client.get(f"/v1/jobs/{job_id}").json()["status"] == "running"

    queue = client.app.state.jobs
    assert queue.jobs.claim(job_id, again=True)  # the retry takes the row left running
    client.portal.call(execute, queue, job_id)
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "done" and job["result"] == stored
    assert job["result_url"] == f"/v1/selections/{job_id}"
    assert [s["id"] for s in client.get("/v1/selections").json()["items"]] == [job_id]
    assert len(calls) == 1
    # a plain run (not a retry) never takes a running job
    assert not queue.jobs.claim(job_id)
