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
