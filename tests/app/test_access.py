"""Access (app.access): API keys per workspace and scope, stored hashed; every stored result is
invisible (404) to the keys of other workspaces, on every route of openapi.json that takes an id;
OBSERVA_API_KEY stays an admin key of the default workspace; old store files are migrated."""

from __future__ import annotations

import json
import os
import re
import shutil
import sqlite3
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.access import KeyStore
from app.db import NO_WORKSPACE, Store
from app.main import create_app
from app.settings import Settings
from core.measurement_io import format_measurements_csv
from core.measurement_set import MeasurementSet
from core.robot import load_example

FK = {"robot_id": "seed", "q": [[0.0] * 6]}
#: The path parameters of openapi.json naming stored results, by the kind of result.
ID_PARAMETERS = {
    "robot_id": "robots",
    "selection_id": "selections",
    "calibration_id": "calibrations",
    "key_id": "keys",
    "job_id": "jobs",
}
#: The fields a POST body gives instead of an id field (at most one of them is allowed).
INLINE_ALTERNATIVES = {
    "robot_id": ["robot"],
    "nominal_robot_id": ["nominal"],
    "real_robot_id": ["real", "perturbation"],
    "selection_id": ["poses"],
}
#: The fields of POST bodies naming stored results, by the kind of result.
B_IDS = {
    "robot_id": "robots",
    "nominal_robot_id": "robots",
    "real_robot_id": "robots",
    "selection_id": "selections",
    "calibration_id": "calibrations",
}


def _keys(db_url: str, *specs: tuple[str, str]) -> list[str]:
    """Tokens of new keys ``(workspace, scope)`` in the store at ``db_url``."""
    store = Store.open(db_url)
    try:
        return [KeyStore(store).create(ws, scope)[1] for ws, scope in specs]
    finally:
        store.close()


def _h(token: str) -> dict[str, str]:
    return {"X-API-Key": token}


def _example(doc: dict[str, Any], operation: dict[str, Any]) -> dict[str, Any]:
    ref = operation["requestBody"]["content"]["application/json"]["schema"]["$ref"]
    schema = doc["components"]["schemas"][ref.rsplit("/", 1)[1]]
    assert schema.get("examples"), f"{ref} has no example to send"
    return dict(schema["examples"][0])


def _world(client: Any, token: str) -> dict[str, list[str]]:
    """Results stored with ``token``: a robot, a selection, a calibration (and its robot)."""
    doc = client.get("/openapi.json").json()
    robot = {**load_example("seed").to_dict(), "id": "b-arm", "name": "workspace B's arm"}
    r = client.post("/v1/robots", json=robot, headers=_h(token))
    assert r.status_code == 200, r.text
    body = {**_example(doc, doc["paths"]["/v1/selections"]["post"]), "robot_id": "b-arm"}
    selection = client.post("/v1/selections", json=body, headers=_h(token))
    assert selection.status_code == 200, selection.text
    work = {"q": [c["q"] for c in body["candidates"]]}
    task = {**body, "criterion": "I", "work": work, "accuracy_map": True}
    task["noise"] = {"position_mm": 0.02, "orientation_deg": 0.01}
    task_selection = client.post("/v1/selections", json=task, headers=_h(token))
    assert task_selection.status_code == 200, task_selection.text
    body = {**_example(doc, doc["paths"]["/v1/calibrations"]["post"]), "robot_id": "b-arm"}
    calibration = client.post("/v1/calibrations", json=body, headers=_h(token))
    assert calibration.status_code == 200, calibration.text
    return {
        "robots": ["b-arm", calibration.json()["robot_id"]],
        "selections": [selection.json()["id"], task_selection.json()["id"]],
        "calibrations": [calibration.json()["id"]],
    }


def _calibration_csv(doc: dict[str, Any]) -> str:
    measurements = _example(doc, doc["paths"]["/v1/calibrations"]["post"])["measurements"]
    ms = MeasurementSet.from_lists(
        [m["q"] for m in measurements],
        [m["measure"] for m in measurements],
        [m["value"] for m in measurements],
    )
    return format_measurements_csv(ms)


@pytest.fixture(scope="module")
def worlds(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """One service shared by the isolation walks: admin keys ``a`` and ``b`` of workspaces
    cell-a and cell-b, and ``world``, what B stored (robots, selections, a calibration, a job,
    B's key id)."""
    url = f"sqlite:///{tmp_path_factory.mktemp('worlds') / 'observa.db'}"
    a, b = _keys(url, ("cell-a", "admin"), ("cell-b", "admin"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient
    with TestClient(create_app(Settings(database_url=url, engine_processes=False))) as client:
        world = _world(client, b)
        doc = client.get("/openapi.json").json()
        body = {**_example(doc, doc["paths"]["/v1/selections"]["post"]), "robot_id": "b-arm"}
        headers = {**_h(b), "Prefer": "respond-async"}
        queued = client.post("/v1/selections", json=body, headers=headers)
        assert queued.status_code == 202, queued.text
        job = _wait_job(client, queued.json()["id"], b)
        assert job["status"] == "done", job
        world["jobs"] = [job["id"]]
        world["selections"].append(job["result"]["id"])
        world["keys"] = [_key_id(b)]
        yield {"client": client, "a": a, "b": b, "world": world, "url": url}


def _key_id(token: str) -> str:
    return token[len("obs_") : len("obs_") + 16]  # obs_<16 hex id>_<secret>


def _wait_job(client: Any, job_id: str, token: str, timeout_s: float = 60.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}", headers=_h(token)).json()
        if job["status"] in {"done", "failed", "cancelled"}:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} still {job['status']}")


#: The committed OpenAPI document (drift-tested against the app by test_openapi).
DOC = json.loads((Path(__file__).resolve().parents[2] / "openapi.json").read_text())
#: Every route of the API that reads one stored thing by its id, and the kinds it reads.
ID_ROUTES = [
    (method, path)
    for path, item in DOC["paths"].items()
    for method in ("get", "delete")
    if method in item and "{" in path
]
#: Every listing under /v1 (no id in the path).
LIST_ROUTES = [p for p, item in DOC["paths"].items() if "get" in item and p.startswith("/v1/")]
LIST_ROUTES = [p for p in LIST_ROUTES if "{" not in p]


def test_the_walks_cover_every_kind_of_stored_result() -> None:
    paths = {path for _, path in ID_ROUTES}
    for wanted in (
        "/v1/robots/{robot_id}/urdf",
        "/v1/robots/{robot_id}/dh.csv",
        "/v1/selections/{selection_id}/plan.csv",
        "/v1/selections/{selection_id}/preview.png",
        "/v1/selections/{selection_id}/accuracy.png",
        "/v1/calibrations/{calibration_id}/report",
        "/v1/jobs/{job_id}",
        "/v1/keys/{key_id}",
    ):
        assert wanted in paths, wanted
    assert ("delete", "/v1/jobs/{job_id}") in ID_ROUTES and len(ID_ROUTES) >= 12
    assert {"/v1/robots", "/v1/selections", "/v1/calibrations", "/v1/keys"} <= set(LIST_ROUTES)


@pytest.mark.parametrize(("method", "path"), ID_ROUTES, ids=[f"{m} {p}" for m, p in ID_ROUTES])
def test_a_key_of_workspace_a_gets_404_on_every_result_of_workspace_b(
    worlds: dict[str, Any], method: str, path: str
) -> None:
    client, a, b, world = worlds["client"], worlds["a"], worlds["b"], worlds["world"]
    names = re.findall(r"{(\w+)}", path)
    unknown = [n for n in names if n not in ID_PARAMETERS]
    assert not unknown, f"{path}: add {unknown} to ID_PARAMETERS and to worlds"
    own = []
    for value in world[ID_PARAMETERS[names[0]]]:
        url = path.replace(f"{{{names[0]}}}", value)
        theirs = client.request(method.upper(), url, headers=_h(a))
        assert theirs.status_code == 404, (url, theirs.status_code)
        assert value not in theirs.text.replace(repr(value), "")  # only the echoed id
        if method == "delete":  # B's job or key is left as it was, and B reads it
            kind = ID_PARAMETERS[names[0]]
            check = f"/v1/jobs/{value}" if kind == "jobs" else "/v1/keys"
            mine = client.get(check, headers=_h(b))
            assert mine.status_code == 200 and value in mine.text
            assert '"revoked_at":null' in mine.text.replace(" ", "") or kind == "jobs"
            assert kind != "jobs" or mine.json()["status"] == "done"
        else:
            mine = client.get(url, headers=_h(b))
        own.append(mine.status_code)
    # Each route serves at least one of B's results to B (the accuracy map exists only for the
    # criterion-I selection: 404 for the others, to B too).
    assert 200 in own and set(own) <= {200, 404}, (path, own)


@pytest.mark.parametrize("path", LIST_ROUTES)
def test_lists_show_only_the_workspaces_own_results(worlds: dict[str, Any], path: str) -> None:
    client, a, b, world = worlds["client"], worlds["a"], worlds["b"], worlds["world"]
    every_id = [i for ids in world.values() for i in ids]
    own = client.get(path, headers=_h(b))
    assert own.status_code == 200 and any(i in own.text for i in every_id), path
    theirs = client.get(path, headers=_h(a))
    assert theirs.status_code == 200, path
    assert not any(i in theirs.text for i in every_id), path


def test_the_examples_stay_visible_to_every_workspace(worlds: dict[str, Any]) -> None:
    client, a = worlds["client"], worlds["a"]
    assert client.get("/v1/robots/seed", headers=_h(a)).status_code == 200
    assert "seed" in {r["id"] for r in client.get("/v1/robots", headers=_h(a)).json()}


def test_posts_taking_robot_ids_of_another_workspace_are_404(make_client, db_url) -> None:
    a, b = _keys(db_url, ("cell-a", "write"), ("cell-b", "write"))
    client = make_client()
    world = _world(client, b)
    doc = client.get("/openapi.json").json()
    walked = []
    for path, item in doc["paths"].items():
        operation = item.get("post")
        if operation is None:
            continue
        content = operation.get("requestBody", {}).get("content", {})
        if "multipart/form-data" in content:
            ref = content["multipart/form-data"]["schema"]["$ref"]
            fields = doc["components"]["schemas"][ref.rsplit("/", 1)[1]]["properties"]
            assert set(fields) & {"robot_id"}, path
            form = {"robot_id": "b-arm"}
            files = {"file": ("jig.csv", _calibration_csv(doc), "text/csv")}
            mine = client.post(path, data=form, files=files, headers=_h(b))
            theirs = client.post(path, data=form, files=files, headers=_h(a))
            assert (mine.status_code, theirs.status_code) == (200, 404), (path, theirs.text)
            walked.append(path)
            continue
        ref = content["application/json"]["schema"]["$ref"]
        properties = doc["components"]["schemas"][ref.rsplit("/", 1)[1]]["properties"]
        for field in (p for p in properties if p.endswith("_id")):
            assert field in B_IDS, f"{path}: {field} not walked"
            body = _example(doc, operation)
            body[field] = world[B_IDS[field]][0]
            for alternative in INLINE_ALTERNATIVES.get(field, []):
                body.pop(alternative, None)
            mine = client.post(path, json=body, headers=_h(b))
            assert mine.status_code == 200, (path, field, mine.text)
            theirs = client.post(path, json=body, headers=_h(a))
            assert theirs.status_code == 404, (path, field, theirs.text)
            assert field in theirs.json()["detail"]
            walked.append(f"{path} {field}")
    assert len(walked) >= 10, walked  # fk, observability, candidates, selections, ...


def test_a_calibrated_robot_of_another_workspace_is_404_in_compensation(
    make_client, db_url
) -> None:
    a, b = _keys(db_url, ("cell-a", "admin"), ("cell-b", "write"))
    client = make_client()
    cal_robot = _world(client, b)["robots"][1]
    body = {"robot_id": cal_robot, "q": [[0.0, -30.0, 20.0, 0.0, 40.0, 0.0]]}
    assert client.post("/v1/compensation", json=body, headers=_h(b)).status_code == 200
    assert client.post("/v1/compensation", json=body, headers=_h(a)).status_code == 404


def test_scopes_read_write_admin(make_client, db_url) -> None:
    read, write, admin = _keys(db_url, ("w", "read"), ("w", "write"), ("w", "admin"))
    client = make_client()
    robot = {**load_example("seed").to_dict(), "id": "mine"}
    r = client.post("/v1/fk", json=FK, headers=_h(read))
    assert r.status_code == 403 and "'read'" in r.json()["detail"]
    assert client.post("/v1/robots", json=robot, headers=_h(read)).status_code == 403
    assert client.get("/v1/robots/mine", headers=_h(read)).status_code == 404  # not stored
    assert client.post("/v1/robots", json=robot, headers=_h(write)).status_code == 200
    for token in (read, write, admin):
        assert client.get("/v1/robots/mine", headers=_h(token)).status_code == 200
        assert client.get("/v1/selections", headers=_h(token)).status_code == 200
    assert client.post("/v1/fk", json=FK, headers=_h(admin)).status_code == 200


def test_revoked_unknown_and_missing_keys_are_401(make_client, db_url) -> None:
    (token,) = _keys(db_url, ("w", "write"))
    client = make_client()
    assert client.post("/v1/fk", json=FK, headers=_h(token)).status_code == 200
    bearer = {"Authorization": f"Bearer {token}"}
    assert client.get("/v1/robots/seed", headers=bearer).status_code == 200
    store = Store.open(db_url)
    key_id = KeyStore(store).list()[0]["id"]
    assert KeyStore(store).revoke(key_id) and not KeyStore(store).revoke(key_id)
    r = client.post("/v1/fk", json=FK, headers=_h(token))
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    # Revoking the last key does not reopen the service.
    assert client.post("/v1/fk", json=FK).status_code == 401
    forged = token[:-4] + ("AAAA" if not token.endswith("AAAA") else "BBBB")
    (other,) = [KeyStore(store).create("w", "write")[1]]
    store.close()
    assert client.post("/v1/fk", json=FK, headers=_h(forged)).status_code == 401
    assert client.post("/v1/fk", json=FK, headers=_h(other[:-1])).status_code == 401
    assert client.post("/v1/fk", json=FK, headers=_h(other)).status_code == 200
    assert client.get("/healthz").status_code == 200  # probes stay open
    assert client.get("/readyz").status_code == 200


def test_the_store_keeps_no_token(make_client, db_url, tmp_path: Path) -> None:
    tokens = _keys(db_url, ("w", "read"), ("w", "admin"))
    client = make_client()
    assert client.get("/v1/robots", headers=_h(tokens[0])).status_code == 200
    raw = b"".join(p.read_bytes() for p in tmp_path.glob("observa.db*"))
    assert re.search(rb"obs_[0-9a-f]{16}_", raw) is None  # no token ("jobs_" is a table's)
    for token in tokens:
        secret = token[len("obs_") + 16 + 1 :]  # obs_<16 hex id>_<secret>
        assert token.encode() not in raw and secret.encode() not in raw
        assert secret[:12].encode() not in raw
    store = Store.open(db_url)
    listed = KeyStore(store).list()
    store.close()
    assert [k["scope"] for k in listed] == ["read", "admin"]
    assert all("digest" not in k and "salt" not in k for k in listed)


def test_observa_api_key_is_an_admin_key_of_the_default_workspace(make_client, db_url) -> None:
    (other,) = _keys(db_url, ("cell-b", "write"))
    client = make_client(api_key="env-secret")
    env = _h("env-secret")
    robot = {**load_example("seed").to_dict(), "id": "default-arm"}
    assert client.post("/v1/robots", json=robot, headers=env).status_code == 200
    assert client.get("/v1/robots/default-arm", headers=env).status_code == 200
    assert client.get("/v1/robots/default-arm", headers=_h(other)).status_code == 404
    b_world = _world(client, other)
    assert client.get(f"/v1/selections/{b_world['selections'][0]}", headers=env).status_code == 404
    assert client.post("/v1/fk", json=FK, headers={"X-API-Key": "wrong"}).status_code == 401
    assert client.post("/v1/fk", json=FK).status_code == 401


def test_an_open_service_is_the_default_workspace(make_client, db_url) -> None:
    client = make_client()
    robot = {**load_example("seed").to_dict(), "id": "open-arm"}
    assert client.post("/v1/robots", json=robot).status_code == 200  # no key: open (today)
    client_env = make_client(api_key="k")
    assert client_env.get("/v1/robots/open-arm", headers=_h("k")).status_code == 200
    (token,) = _keys(db_url, ("elsewhere", "admin"))
    assert client.post("/v1/fk", json=FK).status_code == 401  # a key exists: closed
    assert client.get("/v1/robots/open-arm", headers=_h(token)).status_code == 404


def test_every_v1_operation_requires_a_key(make_client) -> None:
    """Every /v1 operation of openapi.json runs the key check (whose principal get_store reads)."""
    client = make_client(api_key="k")
    doc = client.get("/openapi.json").json()
    checked = 0
    for path, item in doc["paths"].items():
        if not path.startswith("/v1/"):
            continue
        for method, operation in item.items():
            url = re.sub(r"{\w+}", "x", path)
            if "multipart/form-data" in operation.get("requestBody", {}).get("content", {}):
                r = client.request(method.upper(), url, files={"file": ("x.csv", b"q1\n")})
            else:
                r = client.request(method.upper(), url, json={})
            assert r.status_code == 401, (method, path, r.status_code)
            checked += 1
    assert checked >= 12


def test_a_store_view_of_no_workspace_reads_and_writes_nothing(db_url) -> None:
    store = Store.open(db_url)
    store.put_result("selection", "s1", {}, {"id": "s1"})
    blind = store.scoped(NO_WORKSPACE)
    assert blind.get_result("selection", "s1") is None and blind.list_results("selection") == []
    with pytest.raises(RuntimeError):
        blind.put_result("selection", "s2", {}, {})
    with pytest.raises(RuntimeError):
        blind.put_robot(load_example("seed").to_dict(), "r2")
    assert store.scoped("other").get_result("selection", "s1") is None
    assert store.get_result("selection", "s1") == {"id": "s1"}
    store.close()


OLD_SCHEMA = """
CREATE TABLE robots (id VARCHAR(64) PRIMARY KEY, name VARCHAR(200), body JSON,
    source VARCHAR(32), created_at DATETIME);
CREATE TABLE selections (id VARCHAR(64) PRIMARY KEY, request JSON, result JSON,
    created_at DATETIME);
CREATE TABLE calibrations (id VARCHAR(64) PRIMARY KEY, request JSON, result JSON,
    created_at DATETIME);
"""


@pytest.mark.parametrize("reopen", [1, 2])
def test_an_old_store_file_gets_workspace_columns(make_client, tmp_path: Path, reopen) -> None:
    path = tmp_path / "old.db"
    with sqlite3.connect(path) as db:
        db.executescript(OLD_SCHEMA)
        robot = json.dumps(load_example("seed").to_dict())
        db.execute(
            "INSERT INTO robots VALUES ('old-arm', 'seed', ?, 'user', '2025-01-01 00:00:00')",
            (robot,),
        )
        db.execute("INSERT INTO selections VALUES ('old1', '{}', '{}', '2025-01-01 00:00:00')")
    url = f"sqlite:///{path}"
    for _ in range(reopen):  # a second start finds the columns and changes nothing
        Store.open(url).close()
    with sqlite3.connect(path) as db:
        for table in ("robots", "selections", "calibrations"):
            columns = {row[1] for row in db.execute(f"PRAGMA table_info({table})")}
            assert "workspace" in columns, table
            indexes = {row[1] for row in db.execute(f"PRAGMA index_list({table})")}
            assert f"ix_{table}_workspace" in indexes
    (token,) = _keys(url, ("cell-b", "read"))
    client = make_client(database_url=url, api_key="env")
    assert client.get("/v1/robots/old-arm", headers=_h("env")).status_code == 200
    assert client.get("/v1/robots/old-arm", headers=_h(token)).status_code == 404
    listed = client.get("/v1/selections", headers=_h("env")).json()["items"]
    assert [i["id"] for i in listed] == ["old1"]
    assert client.get("/v1/selections", headers=_h(token)).json()["items"] == []
    assert client.get("/v1/robots/seed", headers=_h(token)).status_code == 200


def test_scope_order_and_header_parsing() -> None:
    from app.access import Principal, digest, needed_scope, token_of_headers

    read, write, admin = (Principal("w", s) for s in ("read", "write", "admin"))
    assert [p.allows("read") for p in (read, write, admin)] == [True, True, True]
    assert [p.allows("write") for p in (read, write, admin)] == [False, True, True]
    assert [p.allows("admin") for p in (read, write, admin)] == [False, False, True]
    assert [needed_scope(m) for m in ("GET", "post", "DELETE", "TRACE")] == [
        "read",
        "write",
        "write",
        "admin",
    ]
    assert token_of_headers([(b"authorization", b"Bearer  t1 "), (b"x-api-key", b"t2")]) == "t2"
    assert token_of_headers([(b"authorization", b"bearer t1")]) == "t1"
    assert token_of_headers([(b"authorization", b"Basic dXNlcg==")]) is None
    salt_a, salt_b = b"a" * 16, b"b" * 16
    assert digest(salt_a, "s") == digest(salt_a, "s") != digest(salt_b, "s")


def test_in_process_code_can_act_for_a_workspace(make_client, db_url) -> None:
    """A job replaying a stored request sets the principal in the ASGI scope (no key needed)."""
    import warnings

    from app.access import PRINCIPAL_SCOPE_KEY, Principal
    from app.main import create_app
    from app.settings import Settings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient

    app = create_app(Settings(database_url=db_url, engine_processes=False, api_key="k"))

    class ActForCellJ:
        def __init__(self, inner: Any) -> None:
            self.inner = inner

        async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
            if scope["type"] == "http":
                scope[PRINCIPAL_SCOPE_KEY] = Principal("cell-j", "write", "job")
            await self.inner(scope, receive, send)

    app.add_middleware(ActForCellJ)
    robot = {**load_example("seed").to_dict(), "id": "job-arm"}
    with TestClient(app) as replayed:
        assert replayed.post("/v1/robots", json=robot).status_code == 200
    (j, other) = _keys(db_url, ("cell-j", "read"), ("cell-k", "read"))
    client = make_client(api_key="k")
    assert client.get("/v1/robots/job-arm", headers=_h(j)).status_code == 200
    assert client.get("/v1/robots/job-arm", headers=_h(other)).status_code == 404
    assert client.get("/v1/robots/job-arm", headers=_h("k")).status_code == 404


def test_admin_keys_manage_the_keys_of_their_own_workspace(make_client, db_url) -> None:
    admin_a, write_a, admin_b = _keys(
        db_url, ("cell-a", "admin"), ("cell-a", "write"), ("cell-b", "admin")
    )
    client = make_client(api_key="env")
    assert client.get("/v1/keys", headers=_h(write_a)).status_code == 403
    listed = client.get("/v1/keys", headers=_h(admin_a)).json()
    pairs = [(k["workspace"], k["scope"]) for k in listed]
    assert pairs == [("cell-a", "admin"), ("cell-a", "write")]
    assert all("token" not in k and "digest" not in k for k in listed)
    made = client.post("/v1/keys", json={"scope": "read", "name": "viewer"}, headers=_h(admin_a))
    assert made.status_code == 200 and made.json()["workspace"] == "cell-a"
    token = made.json()["token"]
    assert client.get("/v1/selections", headers=_h(token)).status_code == 200
    assert client.post("/v1/fk", json=FK, headers=_h(token)).status_code == 403
    other = {"scope": "admin", "workspace": "cell-b"}
    assert client.post("/v1/keys", json=other, headers=_h(admin_a)).status_code == 403
    b_id = admin_b[4:20]
    assert client.delete(f"/v1/keys/{b_id}", headers=_h(admin_a)).status_code == 404
    assert client.get("/v1/robots", headers=_h(admin_b)).status_code == 200  # untouched
    revoked = client.delete(f"/v1/keys/{made.json()['id']}", headers=_h(admin_a))
    assert revoked.status_code == 200 and revoked.json()["revoked_at"] is not None
    assert client.get("/v1/selections", headers=_h(token)).status_code == 401
    # The operator's key makes keys of any workspace.
    made = client.post("/v1/keys", json=other, headers=_h("env"))
    assert made.status_code == 200 and made.json()["workspace"] == "cell-b"
    bad = client.post("/v1/keys", json={"scope": "root"}, headers=_h("env"))
    assert bad.status_code == 422


def test_an_open_service_makes_no_key_over_http(client) -> None:
    r = client.post("/v1/keys", json={"scope": "admin"})
    assert r.status_code == 403 and "observa keys create" in r.json()["detail"]
    assert client.post("/v1/fk", json=FK).status_code == 200  # still open


def test_every_store_getter_hides_other_workspaces(db_url) -> None:
    """Each ``Store.get_*`` (those added later too) answers None for another workspace's id."""
    import inspect

    store = Store.open(db_url).scoped("cell-b")
    store.put_robot(load_example("seed").to_dict(), "b-arm")
    for kind in ("selection", "calibration"):
        store.put_result(kind, f"b-{kind}", {"k": 1}, {"id": f"b-{kind}"})
    getters = [n for n in dir(Store) if n.startswith("get_")]
    assert {"get_robot", "get_result", "get_request"} <= set(getters)
    for name in getters:
        params = list(inspect.signature(getattr(Store, name)).parameters)[1:]
        calls = (
            [(kind, f"b-{kind}") for kind in ("selection", "calibration")]
            if params[:1] == ["kind"]
            else [("b-arm",)]
        )
        for args in calls:
            assert getattr(store, name)(*args) is not None, (name, args)
            assert getattr(store.scoped("cell-a"), name)(*args) is None, (name, args)
            assert getattr(store.scoped(NO_WORKSPACE), name)(*args) is None, (name, args)
    store.close()


ACCESS_HEADING = "### Access: API keys, scopes and workspaces"


@pytest.mark.skipif(shutil.which("curl") is None, reason="the README block uses curl")
def test_the_readme_access_block_runs_as_written(tmp_path: Path) -> None:
    """The bash block under README.md's Access heading, verbatim, against a served app on the
    store that ``observa keys`` (this checkout's command line) writes to."""
    from tests.app.browser import REPO, served_app

    text = (REPO / "README.md").read_text(encoding="utf-8")
    match = re.search(re.escape(ACCESS_HEADING) + r".*?```bash\n(.*?)```", text, re.S)
    assert match, f"README.md has no bash block under {ACCESS_HEADING!r}"
    shim = tmp_path / "bin"
    shim.mkdir()
    (shim / "observa").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m app.cli "$@"\n')
    (shim / "observa").chmod(0o755)
    with served_app(tmp_path) as base:
        env = {
            **os.environ,
            "OBSERVA_URL": base,
            "OBSERVA_DATABASE_URL": f"sqlite:///{tmp_path / 'observa.db'}",  # served_app's
            "PATH": f"{shim}{os.pathsep}{os.environ['PATH']}",
            "PYTHONPATH": str(REPO),
        }
        env.pop("OBSERVA_API_KEY", None)
        run = subprocess.run(
            ["bash", "-euo", "pipefail", "-c", match.group(1)],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    lines = run.stdout.strip().splitlines()
    assert lines[-4:] == ["200", "403", "404", "401"], run.stdout
    listed = [line.split("\t") for line in lines[:-4]]
    assert listed[0][:3] == ["id", "workspace", "scope"]
    assert [row[1:4] for row in listed[1:]] == [
        ["cell-3", "write", "cell 3 PLC"],
        ["cell-3", "read", "cell 3 dashboard"],
        ["cell-4", "admin", "-"],
    ]
    assert "obs_" not in "\n".join(lines) and "revoked" in run.stderr
