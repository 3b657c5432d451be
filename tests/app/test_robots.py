"""/v1/robots: the seed robot from the start, store/read/list, 404/409/422, persistence."""

from __future__ import annotations

from fastapi.testclient import TestClient

from core.robot import load_example


def test_seed_robot_is_stored_from_the_start(client: TestClient) -> None:
    r = client.get("/v1/robots/seed")
    assert r.status_code == 200
    body = r.json()
    assert body["id"] == "seed" and body["source"] == "example"
    stored = {k: body[k] for k in ("name", "convention", "joints", "base", "tool")}
    assert stored == load_example("seed").to_dict()
    ids = [x["id"] for x in client.get("/v1/robots").json()]
    assert "seed" in ids


def test_store_read_and_list(client: TestClient) -> None:
    robot = load_example("puma560").to_dict()
    r = client.post("/v1/robots", json={**robot, "id": "cell-3"})
    assert r.status_code == 200, r.text
    assert r.json()["id"] == "cell-3"
    got = client.get("/v1/robots/cell-3").json()
    assert got["joints"] == robot["joints"] and got["source"] == "user"
    r = client.post("/v1/robots", json=robot)
    assert r.status_code == 200 and len(r.json()["id"]) == 32
    ids = [x["id"] for x in client.get("/v1/robots").json()]
    assert {"cell-3", r.json()["id"]} <= set(ids)


def test_duplicate_id_is_409_and_unknown_is_404(client: TestClient) -> None:
    robot = load_example("seed").to_dict()
    assert client.post("/v1/robots", json={**robot, "id": "seed"}).status_code == 409
    r = client.get("/v1/robots/nope")
    assert r.status_code == 404 and "nope" in r.json()["detail"]


def test_invalid_robots_are_422_naming_the_field(client: TestClient) -> None:
    robot = load_example("seed").to_dict()
    mdh_with_beta = {**robot, "convention": "mdh"}
    mdh_with_beta["joints"] = [dict(j) for j in robot["joints"]]
    mdh_with_beta["joints"][2]["beta"] = 1.0
    r = client.post("/v1/robots", json=mdh_with_beta)
    assert r.status_code == 422
    assert "joints[2].beta" in r.json()["detail"][0]["msg"]
    bad_limits = {**robot, "joints": [dict(j) for j in robot["joints"]]}
    bad_limits["joints"][0].update(min=10, max=-10)
    r = client.post("/v1/robots", json=bad_limits)
    assert r.status_code == 422 and "joints[0]" in r.json()["detail"][0]["msg"]
    r = client.post("/v1/robots", json={**robot, "joints": []})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "joints"]


def test_robots_survive_a_restart(make_client) -> None:
    first = make_client()
    robot = load_example("ur10").to_dict()
    assert first.post("/v1/robots", json={**robot, "id": "kept"}).status_code == 200
    second = make_client()
    r = second.get("/v1/robots/kept")
    assert r.status_code == 200 and r.json()["joints"] == robot["joints"]
