"""/v1/compensation: the calibrated robot reaches the nominal robot's TCP with the commands."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from core.kinematics import tcp_frames, tcp_positions
from core.robot import load_example

REAL = load_example("seed", "real")
NOMINAL = load_example("seed")
Q = np.array([[10.0, 20.0, 30.0, 10.0, 40.0, 0.0], [-40.0, -10.0, 45.0, 60.0, -50.0, 90.0]])


def test_nominal_commands_are_corrected(client: TestClient) -> None:
    body = {"robot": REAL.to_dict(), "nominal_robot_id": "seed", "q": Q.tolist()}
    r = client.post("/v1/compensation", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    q = np.array(out["q"])
    # Independent check: the real robot at the corrected commands is where the nominal was.
    np.testing.assert_allclose(tcp_positions(REAL, q), tcp_positions(NOMINAL, Q), atol=5e-3)
    assert all(out["reachable"]) and max(out["residual_mm"]) < 1e-3
    np.testing.assert_allclose(np.array(out["correction_deg"]), q - Q, atol=1e-9)


def test_frame_and_position_targets(client: TestClient) -> None:
    frames = tcp_frames(NOMINAL, Q)
    targets = [dict(zip(("x", "y", "z", "rx", "ry", "rz"), f, strict=True)) for f in frames]
    for match in ("pose", "position"):
        body = {"robot": REAL.to_dict(), "targets": targets, "q": Q.tolist(), "match": match}
        out = client.post("/v1/compensation", json=body).json()
        q = np.array(out["q"])
        np.testing.assert_allclose(tcp_positions(REAL, q), frames[:, :3], atol=5e-3)
        if match == "position":
            assert all(v is None for v in out["orientation_residual_deg"])


def test_compensation_errors(client: TestClient) -> None:
    r = client.post("/v1/compensation", json={"robot_id": "seed", "q": Q.tolist()})
    assert r.status_code == 422 and "nominal" in r.json()["detail"][0]["msg"]
    r = client.post(
        "/v1/compensation",
        json={"robot_id": "seed", "nominal_robot_id": "puma560", "q": [[0] * 5]},
    )
    assert r.status_code == 422
    r = client.post(
        "/v1/compensation", json={"robot_id": "seed", "nominal_robot_id": "zz", "q": Q.tolist()}
    )
    assert r.status_code == 404


def test_a_calibrated_robot_implies_its_nominal(client: TestClient) -> None:
    from .helpers import candidates, jig_measurements

    poses = candidates(client, 80, "position", seed=3)
    measurements = jig_measurements(poses, 0.0, seed=1)
    cal = client.post("/v1/calibrations", json={"robot_id": "seed", "measurements": measurements})
    assert cal.status_code == 200, cal.text
    robot_id = cal.json()["robot_id"]
    implied = client.post("/v1/compensation", json={"robot_id": robot_id, "q": Q.tolist()})
    assert implied.status_code == 200, implied.text
    explicit = client.post(
        "/v1/compensation", json={"robot_id": robot_id, "nominal_robot_id": "seed", "q": Q.tolist()}
    )
    np.testing.assert_allclose(implied.json()["q"], explicit.json()["q"], atol=1e-9)
    # Noise-free data: the real robot at the corrected commands is where the nominal was.
    q = np.array(implied.json()["q"])
    np.testing.assert_allclose(tcp_positions(REAL, q), tcp_positions(NOMINAL, Q), atol=1e-3)
