"""/v1/iso9283: the test poses of a stored robot, and AP / RP equal to the hand computation."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient

HAND = {
    "commanded": [0.0, 0.0, 0.0, 179.0, 0.0, -90.0],
    "attained": [
        [1.0, 0.0, 0.0, -179.0, 0.1, -90.0],
        [0.0, 2.0, 0.0, 179.5, 0.2, -90.0],
        [0.0, 0.0, 3.0, 178.0, 0.3, -90.0],
    ],
}


def test_test_poses_of_a_stored_robot(client: TestClient) -> None:
    r = client.post("/v1/iso9283/poses", json={"robot_id": "ur10", "seed": 0})
    assert r.status_code == 200, r.text
    out = r.json()
    assert [p["name"] for p in out["poses"]] == ["P1", "P2", "P3", "P4", "P5"]
    lo, e = out["cube_min_mm"], out["edge_mm"]
    p1 = out["poses"][0]["frame"]
    assert [p1["x"], p1["y"], p1["z"]] == pytest.approx([v + e / 2 for v in lo])
    assert all(p["reachable"] for p in out["poses"]) and out["status"] == "converged"
    assert len(out["poses"][0]["q"]) == 6


def test_results_equal_the_hand_computation(client: TestClient) -> None:
    after = {"commanded": [0.0, 0.0, 0.0], "attained": [[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]]}
    r = client.post("/v1/iso9283/results", json={"before": [HAND], "after": [after]})
    assert r.status_code == 200, r.text
    (b,), (a,) = r.json()["before"], r.json()["after"]
    assert b["ap_p"] == pytest.approx(math.sqrt(14) / 3)
    assert b["rp_l"] == pytest.approx(2.880078069, abs=1e-8)
    assert (b["ap_a"], b["rp_a"]) == pytest.approx((0.5, 4.5))
    assert a["ap_p"] == pytest.approx(math.sqrt(3) * 0.1 / 3) and a["ap_a"] is None
    assert any("30" in w for w in r.json()["warnings"])


@pytest.mark.parametrize(
    "body",
    [
        {
            "before": [
                {"commanded": [0, 0, 0], "attained": [[0, 0, 0, 1, 1, 1], [0, 0, 0, 1, 1, 1]]}
            ]
        },
        {"before": [{"commanded": [0, 0, 0], "attained": [[0, 0, 0]]}]},
        {"before": [HAND, {"commanded": HAND["commanded"], "attained": HAND["attained"][:2]}]},
        {"before": []},
    ],
)
def test_bad_results_requests_are_422(client: TestClient, body) -> None:
    r = client.post("/v1/iso9283/results", json=body)
    assert r.status_code == 422, r.text
    assert "before" in r.text
