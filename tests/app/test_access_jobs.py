"""Access and jobs (app.access with app.jobs, app.idempotency): a job belongs to the workspace of
the key that submitted it and replays as that key (never with its secret); a key revoked before
its job runs fails the job with 401; idempotency keys are per workspace; jobs and keys stored
before workspaces are migrated."""

from __future__ import annotations

import base64
import hashlib
import json
import re
import sqlite3
import time
from pathlib import Path
from typing import Any

import pytest

from app.access import KeyStore
from app.db import Store
from core.robot import load_example

from .test_access import _h, _key_id, _keys, _wait_job

ASYNC = {"Prefer": "respond-async"}


def _selection(client: Any, token: str) -> dict[str, Any]:
    r = client.post(
        "/v1/candidates",
        json={"robot_id": "seed", "count": 20, "measure": "pose", "seed": 1},
        headers=_h(token),
    )
    assert r.status_code == 200, r.text
    return {"robot_id": "seed", "candidates": r.json()["candidates"], "count": 6}


def _slow_selections(monkeypatch: pytest.MonkeyPatch, seconds: float) -> None:
    import app.routers.selections as module

    real = module.select_poses

    def slow(*args: Any, **kwargs: Any) -> Any:
        time.sleep(seconds)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, "select_poses", slow)


def _job_rows(db_url: str) -> list[dict[str, Any]]:
    path = db_url.removeprefix("sqlite:///")
    with sqlite3.connect(path) as db:
        db.row_factory = sqlite3.Row
        return [dict(r) for r in db.execute("SELECT * FROM jobs ORDER BY created_at")]


def test_a_job_acts_for_the_key_that_submitted_it(make_client, db_url, tmp_path: Path) -> None:
    a, b = _keys(db_url, ("cell-a", "admin"), ("cell-b", "write"))
    client = make_client()  # per-client keys only: no OBSERVA_API_KEY to replay with
    queued = client.post("/v1/selections", json=_selection(client, b), headers={**_h(b), **ASYNC})
    assert queued.status_code == 202, queued.text
    job_id = queued.json()["id"]
    assert client.get(f"/v1/jobs/{job_id}", headers=_h(a)).status_code == 404
    job = _wait_job(client, job_id, b)
    assert job["status"] == "done", job
    selection = job["result"]["id"]
    assert client.get(job["result_url"], headers=_h(b)).json()["id"] == selection
    assert client.get(job["result_url"], headers=_h(a)).status_code == 404
    listed = client.get("/v1/selections", headers=_h(b)).json()["items"]
    assert [i["id"] for i in listed] == [selection]
    assert client.get("/v1/selections", headers=_h(a)).json()["items"] == []
    assert client.delete(f"/v1/jobs/{job_id}", headers=_h(a)).status_code == 404
    assert client.delete(f"/v1/jobs/{job_id}", headers=_h(b)).json()["status"] == "done"
    (row,) = _job_rows(db_url)
    assert (row["workspace"], row["key_id"], row["key_scope"]) == ("cell-b", _key_id(b), "write")
    raw = b"".join(p.read_bytes() for p in tmp_path.glob("observa.db*"))
    secret = b.split("_", 2)[2]
    assert secret.encode() not in raw and re.search(rb"obs_[0-9a-f]{16}_", raw) is None


def test_a_job_of_observa_api_key_is_the_default_workspaces(make_client, db_url) -> None:
    (cell_b,) = _keys(db_url, ("cell-b", "admin"))
    client = make_client(api_key="env")
    queued = client.post(
        "/v1/selections", json=_selection(client, "env"), headers={**_h("env"), **ASYNC}
    )
    job = _wait_job(client, queued.json()["id"], "env")
    assert job["status"] == "done", job
    assert client.get(job["result_url"], headers=_h("env")).status_code == 200
    assert client.get(job["result_url"], headers=_h(cell_b)).status_code == 404
    assert client.get(f"/v1/jobs/{job['id']}", headers=_h(cell_b)).status_code == 404
    (row,) = _job_rows(db_url)
    assert (row["workspace"], row["key_id"], row["key_scope"]) == ("default", "env", "admin")


def test_a_read_key_submits_no_job_and_reserves_no_idempotency_key(make_client, db_url) -> None:
    read, write = _keys(db_url, ("w", "read"), ("w", "write"))
    client = make_client()
    body = _selection(client, write)
    retry = {"Idempotency-Key": "once"}
    r = client.post("/v1/selections", json=body, headers={**_h(read), **ASYNC, **retry})
    assert r.status_code == 403 and "'read'" in r.json()["detail"]
    assert _job_rows(db_url) == []
    # The refused attempt stored nothing under the key: the write key's request runs.
    r = client.post("/v1/selections", json=body, headers={**_h(write), **retry})
    assert r.status_code == 200 and "idempotent-replayed" not in r.headers
    assert client.delete("/v1/jobs/x", headers=_h(read)).status_code == 403


def test_a_job_whose_key_is_revoked_before_it_runs_fails_with_401(
    make_client, db_url, monkeypatch
) -> None:
    _slow_selections(monkeypatch, 1.5)
    first, second = _keys(db_url, ("cell-a", "write"), ("cell-b", "write"))
    client = make_client(engine_workers=1)
    body = _selection(client, first)
    running = client.post("/v1/selections", json=body, headers={**_h(first), **ASYNC})
    waiting = client.post("/v1/selections", json=body, headers={**_h(second), **ASYNC})
    assert running.status_code == waiting.status_code == 202
    store = Store.open(db_url)
    assert KeyStore(store).revoke(_key_id(second))
    store.close()
    admin = Store.open(db_url)
    (other,) = [KeyStore(admin).create("cell-b", "read")[1]]
    admin.close()
    failed = _wait_job(client, waiting.json()["id"], other)
    assert failed["status"] == "failed", failed
    assert failed["error"]["status_code"] == 401 and "revoked" in failed["error"]["detail"]
    assert client.get("/v1/selections", headers=_h(other)).json()["items"] == []
    assert _wait_job(client, running.json()["id"], first)["status"] == "done"


def test_idempotency_keys_are_per_workspace(make_client, db_url) -> None:
    a, b = _keys(db_url, ("cell-a", "write"), ("cell-b", "write"))
    client = make_client()
    body = _selection(client, a)
    retry = {"Idempotency-Key": "same"}
    first_a = client.post("/v1/selections", json=body, headers={**_h(a), **retry})
    first_b = client.post("/v1/selections", json=body, headers={**_h(b), **retry})
    assert first_a.status_code == first_b.status_code == 200
    assert "idempotent-replayed" not in first_b.headers
    assert first_a.json()["id"] != first_b.json()["id"]
    again_a = client.post("/v1/selections", json=body, headers={**_h(a), **retry})
    assert again_a.headers["idempotent-replayed"] == "true"
    assert again_a.json()["id"] == first_a.json()["id"]
    # A different request under B's key is refused in B only; A's stored answer stays.
    other = client.post("/v1/selections", json={**body, "count": 5}, headers={**_h(b), **retry})
    assert other.status_code == 422
    assert client.get(f"/v1/selections/{first_a.json()['id']}", headers=_h(b)).status_code == 404
    # Job submissions too: the same key in two workspaces names two jobs.
    job_a = client.post(
        "/v1/selections", json=body, headers={**_h(a), **ASYNC, "Idempotency-Key": "j"}
    )
    job_b = client.post(
        "/v1/selections", json=body, headers={**_h(b), **ASYNC, "Idempotency-Key": "j"}
    )
    assert job_a.status_code == job_b.status_code == 202
    assert job_a.json()["id"] != job_b.json()["id"]
    for token, queued in ((a, job_a), (b, job_b)):
        assert _wait_job(client, queued.json()["id"], token)["status"] == "done"


#: The jobs and idempotency tables as they were before workspaces (the first jobs version).
OLD_JOB_TABLES = """
CREATE TABLE jobs (id VARCHAR(64) NOT NULL PRIMARY KEY, operation VARCHAR(200) NOT NULL,
    request JSON NOT NULL, status VARCHAR(16) NOT NULL, progress JSON NOT NULL, result JSON,
    result_url VARCHAR(300), error JSON, idempotency_key VARCHAR(200),
    created_at DATETIME NOT NULL, started_at DATETIME, finished_at DATETIME);
CREATE INDEX ix_jobs_status ON jobs (status);
CREATE TABLE idempotency_keys ("key" VARCHAR(300) NOT NULL PRIMARY KEY,
    fingerprint VARCHAR(64) NOT NULL, status_code INTEGER, headers JSON, body BLOB,
    created_at DATETIME NOT NULL);
"""


def test_jobs_and_idempotency_keys_stored_before_workspaces_are_the_default_workspaces(
    make_client, tmp_path: Path
) -> None:
    path = tmp_path / "old.db"
    robot = {**load_example("seed").to_dict(), "id": "old-job-arm"}
    request_body = json.dumps(robot).encode()
    replayed_body = json.dumps({"id": "old-answer"}).encode()
    fingerprint = hashlib.sha256(b"application/json\n" + request_body).hexdigest()
    with sqlite3.connect(path) as db:
        db.executescript(OLD_JOB_TABLES)
        stored = {
            "method": "POST",
            "path": "/v1/robots",
            "content_type": "application/json",
            "body_b64": base64.b64encode(request_body).decode(),
        }
        db.execute(
            "INSERT INTO jobs (id, operation, request, status, progress, created_at)"
            " VALUES ('old-job', 'robots', ?, 'queued', '{}', '2025-01-01 00:00:00')",
            (json.dumps(stored),),
        )
        db.execute(
            "INSERT INTO idempotency_keys VALUES ('/v1/robots retry-1', ?, 200, ?, ?,"
            " '2025-01-01 00:00:00')",
            (fingerprint, json.dumps([["content-type", "application/json"]]), replayed_body),
        )
    url = f"sqlite:///{path}"
    (cell_b,) = _keys(url, ("cell-b", "admin"))  # opens the store: migrates
    Store.open(url).close()  # a second start changes nothing
    with sqlite3.connect(path) as db:
        columns = {r[1] for r in db.execute("PRAGMA table_info(jobs)")}
        assert {"workspace", "key_id", "key_scope"} <= columns
        assert "ix_jobs_workspace" in {r[1] for r in db.execute("PRAGMA index_list(jobs)")}
        keys = list(db.execute('SELECT "key", workspace FROM idempotency_keys'))
        assert keys == [("default /v1/robots retry-1", "default")]
    client = make_client(database_url=url, api_key="env")  # resumes the old queued job
    env = _h("env")
    job = _wait_job(client, "old-job", "env")
    assert job["status"] == "done", job  # it acted as the service's admin, as it would have
    assert client.get("/v1/robots/old-job-arm", headers=env).status_code == 200
    assert client.get("/v1/robots/old-job-arm", headers=_h(cell_b)).status_code == 404
    assert client.get("/v1/jobs/old-job", headers=_h(cell_b)).status_code == 404
    retry = {**env, "Idempotency-Key": "retry-1", "Content-Type": "application/json"}
    again = client.post("/v1/robots", content=request_body, headers=retry)
    assert again.headers["idempotent-replayed"] == "true" and again.json() == {"id": "old-answer"}
    elsewhere = client.post("/v1/robots", content=request_body, headers={**retry, **_h(cell_b)})
    assert "idempotent-replayed" not in elsewhere.headers  # cell-b's own first attempt
    assert elsewhere.status_code == 409  # the robot id is taken (by the default workspace)
