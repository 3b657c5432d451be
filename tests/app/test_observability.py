"""/v1/observability against an independent computation from core's E."""

from __future__ import annotations

import math

import numpy as np
from fastapi.testclient import TestClient

from core.jacobian import error_propagation, pose_jacobian
from core.measurements import Noise
from core.robot import load_example

from .helpers import candidates


def test_indices_match_singular_values_of_e(client: TestClient) -> None:
    poses = candidates(client, 40, "pose")
    r = client.post("/v1/observability", json={"robot_id": "seed", "poses": poses})
    assert r.status_code == 200, r.text
    out = r.json()
    q = np.array([p["q"] for p in poses])
    E = error_propagation(load_example("seed"), q, "pose", out["parameters"]).E
    s = np.linalg.svd(E, compute_uv=False)
    L, M = len(out["parameters"]), 40
    assert out["rank"] == L and out["n_rows"] == 240
    np.testing.assert_allclose(
        out["indices"]["O1"], np.prod(s ** (1 / L)) / math.sqrt(M), rtol=1e-9
    )
    np.testing.assert_allclose(out["indices"]["O2"], s[-1] / s[0], rtol=1e-9)
    np.testing.assert_allclose(out["indices"]["O3"], s[-1], rtol=1e-9)
    np.testing.assert_allclose(out["indices"]["O4"], s[-1] ** 2 / s[0], rtol=1e-9)
    np.testing.assert_allclose(out["indices"]["O5"], 1 / np.sum(1 / s), rtol=1e-9)
    np.testing.assert_allclose(out["indices"]["logdet"], 2 * np.sum(np.log(s)), rtol=1e-9)
    # The seed's robot: the last joint's offsets fold into the tool; j2.d into j3.d.
    assert {"j6.d", "j6.a", "j2.d"} <= set(out["unidentifiable"])
    assert out["predicted_rms_mm"] is None


def test_predicted_rms_with_noise(client: TestClient) -> None:
    poses = candidates(client, 30, "position")
    noise = {"position_mm": 0.05, "orientation_deg": 0.01}
    out = client.post(
        "/v1/observability", json={"robot_id": "seed", "poses": poses, "noise": noise}
    ).json()
    q = np.array([p["q"] for p in poses])
    model = load_example("seed")
    E = error_propagation(model, q, "position", out["parameters"], Noise(0.05, 0.01)).E
    J = pose_jacobian(model, q, out["parameters"], orientation=False)[0]
    C = np.linalg.inv(E.T @ E)
    expected = math.sqrt(np.mean(np.einsum("pil,lk,pik->p", J, C, J)))
    np.testing.assert_allclose(out["predicted_rms_mm"], expected, rtol=1e-6)
    # Twice the noise, twice the predicted error (Cramér–Rao scales with σ).
    twice = client.post(
        "/v1/observability",
        json={"robot_id": "seed", "poses": poses, "noise": {"position_mm": 0.1}},
    ).json()
    np.testing.assert_allclose(twice["predicted_rms_mm"], 2 * expected, rtol=1e-6)


def test_requested_parameters_the_poses_cannot_identify_are_422(client: TestClient) -> None:
    poses = candidates(client, 20, "position")
    body = {"robot_id": "seed", "poses": poses, "parameters": ["j2.a", "tool.rx", "j6.d", "tool.z"]}
    r = client.post("/v1/observability", json=body)
    assert r.status_code == 422
    msg = r.json()["detail"][0]["msg"]
    assert "tool.rx" in msg or "j6.d" in msg
    ok = {"robot_id": "seed", "poses": poses, "parameters": ["j2.a", "j3.d", "tool.z"]}
    out = client.post("/v1/observability", json=ok).json()
    assert out["parameters"] == ["j2.a", "j3.d", "tool.z"] and out["unidentifiable"] == []
