"""/v1/fk against core forward kinematics; shape errors are 422."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from core.kinematics import tcp_frames
from core.robot import load_example


def test_frames_match_core(client: TestClient) -> None:
    q = np.random.default_rng(0).uniform(-90, 90, size=(5, 6))
    for body in ({"robot_id": "seed"}, {"robot": load_example("seed").to_dict()}):
        r = client.post("/v1/fk", json={**body, "q": q.tolist()})
        assert r.status_code == 200, r.text
        got = np.array(
            [[f[k] for k in ("x", "y", "z", "rx", "ry", "rz")] for f in r.json()["frames"]]
        )
        np.testing.assert_allclose(got, tcp_frames(load_example("seed"), q), atol=1e-9)


def test_joint_count_mismatch_names_the_pose(client: TestClient) -> None:
    r = client.post("/v1/fk", json={"robot_id": "seed", "q": [[0] * 6, [0] * 7]})
    assert r.status_code == 422
    detail = r.json()["detail"][0]
    assert detail["loc"] == ["body", "q", 1] and "6 joint values" in detail["msg"]


def test_nan_and_infinity_are_refused(client: TestClient) -> None:
    for token in (b"NaN", b"Infinity", b"-Infinity"):
        raw = b'{"robot_id": "seed", "q": [[0, 0, ' + token + b", 0, 0, 0]]}"
        r = client.post("/v1/fk", content=raw, headers={"content-type": "application/json"})
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["loc"] == ["body", "q", 0, 2]


def test_robot_and_robot_id_exclusive(client: TestClient) -> None:
    both = {"robot": load_example("seed").to_dict(), "robot_id": "seed", "q": [[0] * 6]}
    assert client.post("/v1/fk", json=both).status_code == 422
    assert client.post("/v1/fk", json={"q": [[0] * 6]}).status_code == 422
    r = client.post("/v1/fk", json={"robot_id": "missing", "q": [[0] * 6]})
    assert r.status_code == 404 and "missing" in r.json()["detail"]


def test_too_many_poses_is_422(make_client) -> None:
    client = make_client(max_candidates=3)
    r = client.post("/v1/fk", json={"robot_id": "seed", "q": [[0] * 6] * 4})
    assert r.status_code == 422 and "at most 3" in r.json()["detail"][0]["msg"]
