"""/v1/compensation: the calibrated robot reaches the nominal robot's TCP with the commands."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from core.kinematics import tcp_frames, tcp_positions
from core.robot import load_example
from tests.app.helpers import model_of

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


def test_corrections_are_the_smallest_signed_angle(client: TestClient) -> None:
    """A −4.5° correction of a command near the −180° limit is −4.5°, not 355.5°."""
    turned = NOMINAL.to_dict()
    turned["joints"][3]["theta"] += 4.5  # the calibrated j4 offset: the command must turn −4.5°
    q_cmd = np.array([[10.0, 20.0, 30.0, -178.0, 40.0, 0.0]])
    body = {"robot": turned, "nominal_robot_id": "seed", "q": q_cmd.tolist()}
    out = client.post("/v1/compensation", json=body).json()
    correction = np.array(out["correction_deg"])
    assert np.all(np.abs(correction) <= 180.0)
    np.testing.assert_allclose(correction[0, 3], -4.5, atol=1e-3)
    np.testing.assert_allclose(np.delete(correction, 3, axis=1), 0.0, atol=1e-3)
    # q itself stays within the limits (−182.5° is 177.5°) and reaches the nominal's TCP.
    q = np.array(out["q"])
    assert out["within_limits"] == [True] and -180.0 <= q[0, 3] <= 180.0
    calibrated = model_of(turned)
    np.testing.assert_allclose(tcp_frames(calibrated, q), tcp_frames(NOMINAL, q_cmd), atol=1e-3)


def test_match_position_acts_on_commands(client: TestClient) -> None:
    """match='position' with nominal commands solves for position only (it was ignored)."""
    for match in ("pose", "position"):
        body = {"robot": REAL.to_dict(), "nominal_robot_id": "seed", "q": Q.tolist()}
        out = client.post("/v1/compensation", json={**body, "match": match}).json()
        orientation = out["orientation_residual_deg"]
        if match == "position":
            assert all(v is None for v in orientation), orientation
        else:
            assert all(v is not None and v < 1e-3 for v in orientation), orientation
        np.testing.assert_allclose(
            tcp_positions(REAL, np.array(out["q"])), tcp_positions(NOMINAL, Q), atol=5e-3
        )


def test_options_without_effect_are_refused(client: TestClient) -> None:
    frames = tcp_frames(NOMINAL, Q)
    targets = [dict(zip(("x", "y", "z", "rx", "ry", "rz"), f, strict=True)) for f in frames]
    for extra in ({"nominal_robot_id": "seed"}, {"nominal": NOMINAL.to_dict()}):
        r = client.post(
            "/v1/compensation", json={"robot": REAL.to_dict(), "targets": targets, **extra}
        )
        assert r.status_code == 422 and "no effect" in r.json()["detail"][0]["msg"], r.text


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
