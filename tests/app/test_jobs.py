"""Jobs (Prefer: respond-async), fair lanes and shedding, idempotency keys, durability."""

from __future__ import annotations

import threading
import time

from core.robot import load_example

from .helpers import candidates

ASYNC = {"Prefer": "respond-async"}


def _selection(client, n: int = 30) -> dict:
    return {"robot_id": "seed", "candidates": candidates(client, n, "pose"), "count": 6}


def _wait(client, job_id: str, until: set[str], timeout: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in until:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} still {job['status']}")


def _slow_selections(monkeypatch, seconds: float) -> None:
    import app.routers.selections as module

    real = module.select_poses

    def slow(*args, **kwargs):
        time.sleep(seconds)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, "select_poses", slow)


def test_a_selection_runs_as_a_job(client) -> None:
    body = _selection(client)
    r = client.post("/v1/selections", json=body, headers=ASYNC)
    assert r.status_code == 202, r.text
    assert r.headers["preference-applied"] == "respond-async"
    job_id = r.json()["id"]
    assert r.headers["location"] == f"/v1/jobs/{job_id}"
    job = _wait(client, job_id, {"done", "failed"})
    assert job["status"] == "done", job
    assert job["progress"]["fraction"] == 1.0
    stored = client.get(job["result_url"]).json()
    assert stored["id"] == job["result"]["id"] and len(stored["selected"]) == 6


def test_a_bad_job_fails_with_the_422(client) -> None:
    body = {**_selection(client), "count": 999}
    job_id = client.post("/v1/selections", json=body, headers=ASYNC).json()["id"]
    job = _wait(client, job_id, {"done", "failed"})
    assert job["status"] == "failed" and job["error"]["status_code"] == 422
    assert client.get("/v1/jobs/nope").status_code == 404


def test_delete_cancels_a_running_job_and_nothing_is_stored(make_client, monkeypatch) -> None:
    _slow_selections(monkeypatch, 3.0)
    client = make_client(engine_workers=1)
    body = _selection(client)
    running = client.post("/v1/selections", json=body, headers=ASYNC).json()["id"]
    queued = client.post("/v1/selections", json=body, headers=ASYNC).json()["id"]
    _wait(client, running, {"running"})
    t0 = time.monotonic()
    assert client.delete(f"/v1/jobs/{queued}").json()["status"] == "cancelled"
    assert client.delete(f"/v1/jobs/{running}").json()["status"] == "cancelled"
    assert time.monotonic() - t0 < 1.0
    assert client.get("/v1/selections").json()["items"] == []


def test_queued_jobs_survive_a_restart_and_resume(make_client, monkeypatch, db_url) -> None:
    _slow_selections(monkeypatch, 2.0)
    first = make_client(engine_workers=1)
    body = _selection(first)
    ids = [first.post("/v1/selections", json=body, headers=ASYNC).json()["id"] for _ in range(2)]
    _wait(first, ids[0], {"running"})
    first.__exit__(None, None, None)  # shutdown: the running one goes back to queued
    monkeypatch.undo()
    second = make_client(engine_workers=1)
    for job_id in ids:
        assert _wait(second, job_id, {"done", "failed", "cancelled"})["status"] == "done"


def test_fk_never_waits_behind_heavy_work_and_a_full_queue_sheds(make_client, monkeypatch) -> None:
    _slow_selections(monkeypatch, 2.0)
    client = make_client(engine_workers=1, max_queued=1)
    body = _selection(client)
    results: list[int] = []

    def post() -> None:
        results.append(client.post("/v1/selections", json=body).status_code)

    threads = [threading.Thread(target=post) for _ in range(2)]
    for t in threads:
        t.start()
    time.sleep(0.5)  # one running, one waiting: the queue is full
    ready = client.get("/readyz")
    assert ready.status_code == 503 and ready.json()["status"] == "saturated"
    assert ready.json()["queue"]["capacity"] == 2
    refused = client.post("/v1/selections", json=body)
    assert refused.status_code == 503 and refused.headers["retry-after"]
    t0 = time.perf_counter()
    fk = client.post("/v1/fk", json={"robot_id": "seed", "q": [[0.0] * 6]})
    assert fk.status_code == 200 and time.perf_counter() - t0 < 0.5
    for t in threads:
        t.join()
    assert results == [200, 200]
    assert client.get("/readyz").status_code == 200


def test_idempotency_key_returns_the_stored_answer(client) -> None:
    body = _selection(client)
    key = {"Idempotency-Key": "retry-1"}
    first = client.post("/v1/selections", json=body, headers=key)
    again = client.post("/v1/selections", json=body, headers=key)
    assert first.status_code == again.status_code == 200
    assert again.json()["id"] == first.json()["id"]
    assert again.headers["idempotent-replayed"] == "true"
    assert len(client.get("/v1/selections").json()["items"]) == 1
    other = client.post("/v1/selections", json={**body, "count": 5}, headers=key)
    assert other.status_code == 422 and other.json()["detail"][0]["loc"] == [
        "header",
        "Idempotency-Key",
    ]
    # A retried job submission names the same job.
    a = client.post("/v1/selections", json=body, headers={**ASYNC, "Idempotency-Key": "j"})
    b = client.post("/v1/selections", json=body, headers={**ASYNC, "Idempotency-Key": "j"})
    assert a.status_code == b.status_code == 202 and a.json()["id"] == b.json()["id"]


def test_sqlite_is_synchronous_full_in_wal(client) -> None:
    from sqlalchemy import text

    store = client.app.state.store
    with store.engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA synchronous")).scalar() == 2  # FULL


def test_a_calibration_past_its_time_limit_is_a_422(make_client, monkeypatch) -> None:
    import app.routers.calibrations as module

    def slow(job, progress=None):
        time.sleep(3.0)

    monkeypatch.setattr(module, "_compute", slow)
    client = make_client(max_time_limit_s=0.3)
    model = load_example("seed")
    body = {
        "robot_id": "seed",
        "measurements": [
            {"q": [0.0] * model.n_joints, "measure": "position", "value": [1.0, 2.0, 3.0]}
        ]
        * 3,
    }
    r = client.post("/v1/calibrations", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "time_limit_s"]
