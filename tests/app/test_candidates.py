"""/v1/candidates: within the joint limits and the box; reproducible by seed."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from core.kinematics import tcp_positions
from core.robot import load_example


def test_within_limits_reproducible_and_kinds_cycled(client: TestClient) -> None:
    body = {"robot_id": "seed", "count": 90, "measure": "xyz", "seed": 4}
    a = client.post("/v1/candidates", json=body).json()
    assert a == client.post("/v1/candidates", json=body).json()
    q = np.array([c["q"] for c in a["candidates"]])
    lim = load_example("seed").joint_limits_deg()
    assert q.shape == (90, 6)
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    assert [c["measure"] for c in a["candidates"][:4]] == ["x", "y", "z", "x"]
    assert a["candidates"][7]["id"] == "c7"


def test_box_is_respected(client: TestClient) -> None:
    box = {"min": [-600.0, -600.0, -100.0], "max": [600.0, 600.0, 900.0]}
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 50, "seed": 2, "box": box})
    assert r.status_code == 200, r.text
    q = np.array([c["q"] for c in r.json()["candidates"]])
    p = tcp_positions(load_example("seed"), q)
    assert np.all(p >= np.array(box["min"]) - 1e-9) and np.all(p <= np.array(box["max"]) + 1e-9)


def test_bad_box_and_measure_are_422(client: TestClient) -> None:
    bad = {"min": [0, 0, 0], "max": [1, -1, 1]}
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 5, "box": bad})
    assert r.status_code == 422 and "box" in r.json()["detail"][0]["msg"]
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 5, "measure": "w"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "measure"]
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 0})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "count"]
