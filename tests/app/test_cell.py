"""Candidates and selections the cell can measure (issue 14), checked independently over HTTP.

The independent check rebuilds every link from forward kinematics of sub-chains (not from
core.capsules), samples points every ~2 mm along links and beam, and tests them against the
boxes, each other and the tracker by brute force.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from core.kinematics import forward_kinematics
from core.robot import Frame, RobotModel, load_example

RADII = [80.0, 60.0, 50.0, 45.0, 45.0, 40.0]
CLEARANCE = 10.0
TRACKER = np.array([2500.0, 0.0, 300.0])
FIXTURE = {"name": "fixture", "min": [450, -300, -700], "max": [850, 300, -250]}
FLOOR = {"name": "floor", "min": [-3000, -3000, -900], "max": [3000, 3000, -700]}
_STEP_MM = 2.0


def _axis_facing_at_home(model: RobotModel) -> list[float]:
    t = forward_kinematics(model, np.zeros(model.n_joints))[0]
    return (t[:3, :3].T @ (TRACKER - t[:3, 3])).tolist()


def cell_fields(model: RobotModel) -> dict[str, Any]:
    return {
        "instrument": {
            "type": "tracker",
            "position_mm": TRACKER.tolist(),
            "range_mm": [500.0, 20000.0],
            "reflector_mm": [0.0, 0.0, 0.0],
            "reflector_axis": _axis_facing_at_home(model),
            "half_angle_deg": 30.0,
        },
        "obstacles": [FLOOR, FIXTURE],
        "link_radii_mm": RADII,
        "clearance_mm": CLEARANCE,
    }


# ------------------------------------------------------------------ the independent check
def _frames(model: RobotModel, q: np.ndarray) -> list[np.ndarray]:
    """Frame k (k = 0 … n) of a dh_hayati chain: FK of the first k joints without a tool."""
    out = [forward_kinematics(replace(model, joints=model.joints[:1], tool=Frame()), q[:1])[0]]
    out[0] = np.eye(4)  # frame 0 is the base (identity for the seed)
    for k in range(1, model.n_joints + 1):
        sub = replace(model, joints=model.joints[:k], tool=Frame())
        out.append(forward_kinematics(sub, q[:k])[0])
    return out


def _link_points(model: RobotModel, q: np.ndarray) -> list[np.ndarray]:
    """Sampled points of each link's polyline: frame k−1 → after Tz(d_k) → frame k (→ tool)."""
    frames = _frames(model, q)
    links = []
    for k in range(1, model.n_joints + 1):
        j = model.joints[k - 1]
        elbow = frames[k - 1] @ _rz_tz(np.radians(q[k - 1] + j.theta), j.d)
        corners = [frames[k - 1][:3, 3], elbow[:3, 3], frames[k][:3, 3]]
        if k == model.n_joints:
            tool = model.tool
            rot = frames[k][:3, :3]
            base = frames[k][:3, 3]
            corners += [
                base + rot @ [tool.x, 0, 0],
                base + rot @ [tool.x, tool.y, 0],
                base + rot @ [tool.x, tool.y, tool.z],
            ]
        links.append(_sample_polyline(np.array(corners)))
    return links


def _rz_tz(angle: float, d: float) -> np.ndarray:
    out = np.eye(4)
    out[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    out[2, 3] = d
    return out


def _sample_polyline(corners: np.ndarray) -> np.ndarray:
    pts = [corners[:1]]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / _STEP_MM)) + 1)
        pts.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.concatenate(pts)


def _in_box_gap(points: np.ndarray, box: dict[str, Any]) -> np.ndarray:
    lo, hi = np.array(box["min"], float), np.array(box["max"], float)
    out = np.maximum(lo - points, 0) + np.maximum(points - hi, 0)
    return np.linalg.norm(out, axis=1)


def _pair_gap(a: np.ndarray, b: np.ndarray) -> float:
    d = a[:, None, :] - b[None, :, :]
    return float(np.sqrt(np.min(np.einsum("ijk,ijk->ij", d, d))))


def _exempt(model: RobotModel) -> set[tuple[int, int]]:
    """Link pairs touching at the zero pose (the service exempts them, issue 14)."""
    links = _link_points(model, np.zeros(model.n_joints))
    n = model.n_joints
    return {
        (i, j)
        for i in range(n)
        for j in range(i + 2, n)
        if _pair_gap(links[i], links[j]) - RADII[i] - RADII[j] < CLEARANCE
    }


def independent_failure(model: RobotModel, q: np.ndarray, axis: np.ndarray) -> str:
    """'' when the pose is measurable by brute force, else the first failing check."""
    lim = model.joint_limits_deg()
    if np.any(q < lim[:, 0] - 1e-9) or np.any(q > lim[:, 1] + 1e-9):
        return "joint_limits"
    tcp = forward_kinematics(model, q)[0]
    beam = TRACKER - tcp[:3, 3]
    dist = float(np.linalg.norm(beam))
    if not 500.0 <= dist <= 20000.0:
        return "range"
    facing = tcp[:3, :3] @ (axis / np.linalg.norm(axis))
    if np.degrees(np.arccos(np.clip(facing @ beam / dist, -1, 1))) > 30.0 + 1e-6:
        return "facing"
    links = _link_points(model, q)
    ray = tcp[:3, 3] + np.linspace(0, 1, int(dist / _STEP_MM) + 2)[:, None] * beam
    for k in range(model.n_joints - 1):
        if _pair_gap(links[k], ray) < RADII[k] - 1.0:
            return "line_of_sight"
    for box in (FLOOR, FIXTURE):
        if np.any(_in_box_gap(ray, box) == 0.0):
            return "line_of_sight"
    exempt = _exempt(model)
    for i in range(model.n_joints):
        for j in range(i + 2, model.n_joints):
            gap = _pair_gap(links[i], links[j]) - RADII[i] - RADII[j]
            if (i, j) not in exempt and gap < CLEARANCE - 1.0:
                return "self_collision"
    for k, pts in enumerate(links):
        for box in (FLOOR, FIXTURE):
            if float(_in_box_gap(pts, box).min()) - RADII[k] < CLEARANCE - 1.0:
                return "obstacle"
    return ""


def test_the_independent_check_agrees_with_the_engine() -> None:
    # Both checks on random poses: the same first failing reason (so each can fail), except
    # within the 1 mm sampling tolerance of a boundary.
    from app.cell import core_cell
    from app.schemas.cell import CellFields
    from core.feasibility import check_poses

    model = load_example("seed")
    fields = cell_fields(model)
    axis = np.array(fields["instrument"]["reflector_axis"])
    rng = np.random.default_rng(2)
    lim = model.joint_limits_deg()
    q = rng.uniform(lim[:, 0], lim[:, 1], size=(3000, 6))
    engine = check_poses(model, q, core_cell(CellFields(**fields)), short_circuit=False)
    # Every reason represented, a few poses each.
    picks = [
        np.flatnonzero(engine.reason == r)[:4]
        for r in ("", "facing", "line_of_sight", "self_collision", "obstacle")
    ]
    assert all(p.size for p in picks), [p.size for p in picks]
    for i in np.concatenate(picks):
        assert independent_failure(model, q[i], axis) == engine.reason[i], (i, q[i])


# ------------------------------------------------------------------ HTTP
@pytest.fixture
def seed() -> RobotModel:
    return load_example("seed")


def test_candidates_satisfy_the_cell_and_count_rejections(
    client: TestClient, seed: RobotModel
) -> None:
    body = {"robot_id": "seed", "count": 40, "seed": 3} | cell_fields(seed)
    r = client.post("/v1/candidates", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert len(out["candidates"]) == 40
    assert set(out["rejected"]) == {
        "joint_limits",
        "range",
        "facing",
        "line_of_sight",
        "self_collision",
        "obstacle",
    }
    assert out["rejected"]["facing"] > 0
    assert out["draws"] >= 40 + sum(out["rejected"].values())
    axis = np.array(body["instrument"]["reflector_axis"])
    for c in out["candidates"][:12]:
        assert independent_failure(seed, np.array(c["q"]), axis) == "", c


@pytest.mark.parametrize(
    ("patch", "loc"),
    [
        ({"range_mm": [5000, 1000]}, ["body", "instrument", "range_mm"]),
        ({"reflector_axis": [0, 0, 0]}, ["body", "instrument", "reflector_axis"]),
        ({"half_angle_deg": 0}, ["body", "instrument", "half_angle_deg"]),
        ({"half_angle_deg": 90}, ["body", "instrument", "half_angle_deg"]),
        ({"half_angle_deg": -3}, ["body", "instrument", "half_angle_deg"]),
    ],
)
def test_bad_instrument_specs_are_422_naming_the_field(
    client: TestClient, seed: RobotModel, patch: dict[str, Any], loc: list[Any]
) -> None:
    fields = cell_fields(seed)
    fields["instrument"] |= patch
    for path in ("/v1/candidates", "/v1/selections"):
        body: dict[str, Any] = {"robot_id": "seed", "count": 1} | fields
        if path == "/v1/selections":
            body["candidates"] = [{"q": [0, 0, 0, 0, 0, 0]}, {"q": [10, 0, 0, 0, 0, 0]}]
        r = client.post(path, json=body)
        assert r.status_code == 422, (path, r.text)
        assert r.json()["detail"][0]["loc"] == loc, (path, r.json())


def test_bad_obstacle_and_radii_are_422(client: TestClient, seed: RobotModel) -> None:
    fields = cell_fields(seed) | {"obstacles": [{"min": [0, 0, 0], "max": [1, -1, 1]}]}
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 3} | fields)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "obstacles", 0, "max"]
    fields = cell_fields(seed) | {"link_radii_mm": [10, 10]}
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 3} | fields)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "link_radii_mm"]


def test_a_whole_job_with_a_tracker_and_a_fixture(client: TestClient, seed: RobotModel) -> None:
    # Candidates from the joint limits only: the selection re-checks them against the cell.
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 1500, "seed": 5})
    assert r.status_code == 200, r.text
    candidates = r.json()["candidates"]
    fields = cell_fields(seed)
    body = {
        "robot_id": "seed",
        "candidates": candidates,
        "count": 12,
        "seed": 0,
        "order": {"joint_speed_deg_s": [150, 150, 150, 300, 300, 400], "home": [0] * 6},
    } | fields
    r = client.post("/v1/selections", json=body)
    assert r.status_code == 200, r.text
    sel = r.json()
    axis = np.array(fields["instrument"]["reflector_axis"])
    by_id = {c["id"]: np.array(c["q"]) for c in candidates}
    # Every selected pose passes the independent brute-force check.
    for pose_id in sel["selected"]:
        assert independent_failure(seed, by_id[pose_id], axis) == "", pose_id
    # The rejected ones are named with a reason, and a sample of them fails independently.
    rejected = sel["rejected"]
    assert len(rejected) == sum(sel["rejected_counts"].values()) > 0
    assert not {x["id"] for x in rejected} & set(sel["selected"])
    for item in rejected[:10]:
        assert independent_failure(seed, by_id[item["id"]], axis) == item["reason"], item
    # The measuring order: a permutation of the selection, no longer than the selection order.
    order = sel["order"]
    assert sorted(order["ids"]) == sorted(sel["selected"])
    assert order["travel_s"] <= order["selection_order_travel_s"] + 1e-9
    assert [p["id"] for p in sel["poses"]] == order["ids"]
    # Stored, with a preview.
    got = client.get(f"/v1/selections/{sel['id']}")
    assert got.status_code == 200 and got.json()["order"] == order
    png = client.get(f"/v1/selections/{sel['id']}/preview.png")
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    # The measuring plan CSV follows the order and reads back as the upload format.
    plan = client.get(f"/v1/selections/{sel['id']}/plan.csv")
    assert plan.status_code == 200 and plan.headers["content-type"].startswith("text/csv")
    rows = [r for r in plan.text.splitlines() if r and not r.startswith("#")]
    assert rows[0].split(",")[:8] == ["id", "q1", "q2", "q3", "q4", "q5", "q6", "measure"]
    assert [r.split(",")[0] for r in rows[1:]] == order["ids"]
    plan_q = np.array([[float(v) for v in r.split(",")[1:7]] for r in rows[1:]])
    np.testing.assert_array_equal(plan_q, [by_id[i] for i in order["ids"]])


def test_required_pose_that_fails_is_422(client: TestClient, seed: RobotModel) -> None:
    fields = cell_fields(seed)
    axis = np.array(fields["instrument"]["reflector_axis"])
    away = [180.0, 0, 0, 0, 0, 0]
    assert independent_failure(seed, np.array(away), axis) != ""
    cands = [{"id": "away", "q": away}] + [
        {"id": f"k{i}", "q": [0, 5 * i, -5 * i, 0, 10, 0]} for i in range(6)
    ]
    body = {"robot_id": "seed", "candidates": cands, "count": 2, "required": ["away"]} | fields
    # q1 = 180 deg is past the seed's limit: allowed here so that the cell check is what fails.
    body["allow_outside_limits"] = True
    r = client.post("/v1/selections", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "required", 0]
