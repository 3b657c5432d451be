"""The store on PostgreSQL: a throw-away cluster on a Unix socket (no TCP), when the server
binaries (initdb, pg_ctl) and the psycopg driver are present; skipped with the reason otherwise."""

from __future__ import annotations

import pytest

from core.robot import load_example

from .helpers import candidates, jig_measurements
from .pg import postgres_cluster


@pytest.fixture(scope="module")
def postgres_url():
    with postgres_cluster() as url:
        yield url


def test_results_survive_a_restart_on_postgresql(make_client, postgres_url) -> None:
    client = make_client(database_url=postgres_url)
    assert client.get("/readyz").status_code == 200
    robot = load_example("puma560").to_dict()
    assert client.post("/v1/robots", json={**robot, "id": "pg-robot"}).status_code == 200
    assert client.post("/v1/robots", json={**robot, "id": "pg-robot"}).status_code == 409
    cands = candidates(client, 60, "pose")
    sel = client.post(
        "/v1/selections",
        json={"robot_id": "seed", "candidates": cands, "count": 8, "method": "greedy"},
    ).json()
    meas = jig_measurements(candidates(client, 40, "position", seed=3), 0.0, seed=1)
    cal = client.post("/v1/calibrations", json={"robot_id": "seed", "measurements": meas}).json()
    again = make_client(database_url=postgres_url)
    assert again.get(f"/v1/selections/{sel['id']}").json() == sel
    assert again.get(f"/v1/calibrations/{cal['id']}").json() == cal
    assert again.get("/v1/robots/pg-robot").json()["joints"] == robot["joints"]


#: The jobs and idempotency tables as the first jobs version made them on PostgreSQL.
OLD_JOBS = """CREATE TABLE jobs (id VARCHAR(64) NOT NULL PRIMARY KEY,
    operation VARCHAR(200) NOT NULL, request JSON NOT NULL, status VARCHAR(16) NOT NULL,
    progress JSON NOT NULL, result JSON, result_url VARCHAR(300), error JSON,
    idempotency_key VARCHAR(200), created_at TIMESTAMP WITH TIME ZONE NOT NULL,
    started_at TIMESTAMP WITH TIME ZONE, finished_at TIMESTAMP WITH TIME ZONE)"""
OLD_IDEMPOTENCY_KEYS = """CREATE TABLE idempotency_keys (key VARCHAR(300) NOT NULL PRIMARY KEY,
    fingerprint VARCHAR(64) NOT NULL, status_code INTEGER, headers JSON, body BYTEA,
    created_at TIMESTAMP WITH TIME ZONE NOT NULL)"""


def test_an_old_store_gets_workspace_columns_on_postgresql(make_client, postgres_url) -> None:
    """A database made before workspaces: the columns are added at start (jobs and idempotency
    keys too, old keys moved to the default workspace), old rows are the default workspace's,
    and keys of other workspaces do not see them."""
    from sqlalchemy import create_engine, inspect, text

    from app.access import KeyStore
    from app.db import Store

    admin = create_engine(postgres_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text("DROP DATABASE IF EXISTS observa_old"))
        connection.execute(text("CREATE DATABASE observa_old"))
    admin.dispose()
    url = postgres_url.replace("/postgres?", "/observa_old?")
    old = create_engine(url)
    with old.begin() as connection:
        for table in ("selections", "calibrations"):
            connection.execute(
                text(
                    f"CREATE TABLE {table} (id VARCHAR(64) PRIMARY KEY, request JSON,"
                    " result JSON, created_at TIMESTAMP WITH TIME ZONE)"
                )
            )
        connection.execute(
            text(
                "CREATE TABLE robots (id VARCHAR(64) PRIMARY KEY, name VARCHAR(200), body JSON,"
                " source VARCHAR(32), created_at TIMESTAMP WITH TIME ZONE)"
            )
        )
        connection.execute(
            text("INSERT INTO selections VALUES ('old1', '{}', '{}', now())"),
        )
        connection.execute(text(OLD_JOBS))
        connection.execute(text(OLD_IDEMPOTENCY_KEYS))
        connection.execute(
            text("INSERT INTO idempotency_keys VALUES ('/v1/fk k1', 'f', 200, '[]', '', now())")
        )
    store = Store.open(url)
    Store.open(url).close()  # a second start changes nothing
    for table in ("robots", "selections", "calibrations", "jobs", "idempotency_keys"):
        assert "workspace" in {c["name"] for c in inspect(old).get_columns(table)}, table
    assert {"key_id", "key_scope"} <= {c["name"] for c in inspect(old).get_columns("jobs")}
    with old.connect() as connection:
        keys = connection.execute(text("SELECT key, workspace FROM idempotency_keys")).all()
    assert [tuple(k) for k in keys] == [("default /v1/fk k1", "default")]
    old.dispose()
    token = KeyStore(store).create("cell-b", "read")[1]
    store.close()
    client = make_client(database_url=url, api_key="env")
    listed = client.get("/v1/selections", headers={"X-API-Key": "env"}).json()["items"]
    assert [i["id"] for i in listed] == ["old1"]
    assert client.get("/v1/selections", headers={"X-API-Key": token}).json()["items"] == []
