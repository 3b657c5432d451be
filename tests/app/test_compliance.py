"""Joint compliance over HTTP (issue 16): payloads in fk, compensation and calibrations; 422s."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from fastapi.testclient import TestClient

from core.compliance import model_loads, robot_forward_kinematics
from core.frames import frame_from_transform
from core.kinematics import tcp_positions
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate

COMPLIANCE = (8.0, 12.0, 15.0, 20.0, 5.0, 10.0)
KEYS = ("x", "y", "z", "rx", "ry", "rz")


def _compliant(model):
    joints = tuple(replace(j, compliance=c) for j, c in zip(model.joints, COMPLIANCE, strict=True))
    return replace(model, joints=joints)


def _frames(response):
    return np.array([[f[k] for k in KEYS] for f in response.json()["frames"]])


def test_fk_deflects_a_compliant_robot_under_the_payload(client: TestClient) -> None:
    robot = _compliant(load_example("puma560"))
    q = np.random.default_rng(0).uniform(-90, 45, (4, 6))
    body = {"robot": robot.to_dict(), "q": q.tolist(), "allow_outside_limits": True}
    rigid = client.post("/v1/fk", json=body)
    one = client.post("/v1/fk", json={**body, "payload_kg": 10.0})
    each = client.post("/v1/fk", json={**body, "payload_kg": [0.0, 10.0, 10.0, 20.0]})
    for r in (rigid, one, each):
        assert r.status_code == 200, r.text
    expected = frame_from_transform(robot_forward_kinematics(robot, q, model_loads(robot, 10.0, 4)))
    np.testing.assert_allclose(_frames(one), expected, atol=1e-9)
    np.testing.assert_allclose(_frames(each)[0], _frames(rigid)[0], atol=1e-12)
    assert np.all(np.linalg.norm(_frames(one)[:, :3] - _frames(rigid)[:, :3], axis=1) > 0.05)
    assert robot.to_dict()["joints"][1]["compliance"] == 12.0


def test_bad_payloads_are_422_naming_the_field(client: TestClient) -> None:
    body = {"robot_id": "seed", "q": [[0.0] * 6, [10.0] * 6]}
    r = client.post("/v1/fk", json={**body, "payload_kg": -1.0})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "payload_kg"]
    raw = b'{"robot_id": "seed", "q": [[0, 0, 0, 0, 0, 0]], "payload_kg": NaN}'
    r = client.post("/v1/fk", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "payload_kg"]
    r = client.post("/v1/fk", json={**body, "payload_kg": [1.0, 2.0, 3.0]})
    assert r.status_code == 422 and "payload_kg" in str(r.json()["detail"][0]["loc"])


def _measurements(n=80, payload=10.0, seed=16):
    nominal = load_example("puma560")
    real = _compliant(load_example("puma560", "real"))
    limits = nominal.joint_limits_deg()
    q = np.random.default_rng(seed).uniform(limits[:, 0], limits[:, 1], (n, 6))
    kg = np.where(np.arange(n) % 2 == 0, payload, 0.0)
    ms = simulate(real, q, "position", Noise(0.02), seed=1, payload_kg=kg).measurements
    items = [
        {"q": ms.q_deg[i].tolist(), "measure": "position", "value": ms.value_list(i)}
        | ({"payload_kg": float(kg[i])} if kg[i] > 0 else {})
        for i in range(n)
    ]
    return nominal, items


def test_calibration_estimates_compliances_and_the_robot_keeps_them(client: TestClient) -> None:
    nominal, items = _measurements()
    body = {
        "robot": nominal.to_dict(),
        "measurements": items,
        "noise": {"position_mm": 0.02},
        "compliance": True,
    }
    r = client.post("/v1/calibrations", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    est = {e["name"]: e for e in out["estimates"] if e["name"].endswith(".compliance")}
    assert set(est) == {f"j{i}.compliance" for i in range(2, 7)}
    assert "j1.compliance" in out["unidentifiable"]
    for name, e in est.items():
        assert abs(e["estimate"] - COMPLIANCE[int(name[1]) - 1]) <= 3 * e["std"]
    assert out["robot"]["joints"][1]["compliance"] == est["j2.compliance"]["estimate"]
    assert out["predicted_rms_mm"] is not None
    stored = client.post(
        "/v1/fk", json={"robot_id": out["robot_id"], "q": [[0.0] * 6], "payload_kg": 10.0}
    )
    assert stored.status_code == 200
    report = client.get(f"/v1/calibrations/{out['id']}/report")
    assert report.status_code == 200 and "Joint compliance" in report.text
    assert "j1.compliance" in report.text and "µrad/(N·m)" in report.text
    geometric = client.post("/v1/calibrations", json={**body, "compliance": False})
    assert geometric.json()["rms_after_mm"] > 5 * out["rms_after_mm"]


def test_compliance_without_payload_or_with_a_bad_one_is_422(client: TestClient) -> None:
    nominal, items = _measurements(n=40)
    bare = [{k: v for k, v in m.items() if k != "payload_kg"} for m in items]
    body = {"robot": nominal.to_dict(), "noise": {"position_mm": 0.02}, "compliance": True}
    r = client.post("/v1/calibrations", json={**body, "measurements": bare})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"][-1] == "compliance"
    bad = [dict(items[0], payload_kg=-5.0), *items[1:]]
    r = client.post("/v1/calibrations", json={**body, "measurements": bad})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"][:4] == ["body", "measurements", 0, "payload_kg"]


def test_csv_upload_with_a_payload_column(client: TestClient) -> None:
    nominal, items = _measurements()
    stored = client.post("/v1/robots", json={**nominal.to_dict(), "name": "puma"})
    assert stored.status_code in (200, 201), stored.text
    lines = ["q1,q2,q3,q4,q5,q6,measure,value1,value2,value3,payload_kg"]
    for m in items:
        cells = [repr(v) for v in m["q"]] + ["position"] + [repr(v) for v in m["value"]]
        lines.append(",".join(cells + [repr(m.get("payload_kg", 0.0))]))
    r = client.post(
        "/v1/calibrations/csv",
        files={"file": ("m.csv", "\n".join(lines), "text/csv")},
        data={"robot_id": stored.json()["id"], "noise_position_mm": "0.02", "compliance": "true"},
    )
    assert r.status_code == 200, r.text
    assert any(e["name"] == "j3.compliance" for e in r.json()["estimates"])


def test_compensation_takes_the_payload(client: TestClient) -> None:
    robot = _compliant(load_example("puma560", "real"))
    nominal = load_example("puma560")
    limits = nominal.joint_limits_deg() * 0.5
    q = np.random.default_rng(11).uniform(limits[:, 0], limits[:, 1], (3, 6))
    body = {"robot": robot.to_dict(), "nominal": nominal.to_dict(), "q": q.tolist()}
    r = client.post("/v1/compensation", json={**body, "payload_kg": 10.0})
    assert r.status_code == 200, r.text
    q_out = np.array(r.json()["q"])
    held = robot_forward_kinematics(robot, q_out, model_loads(robot, 10.0, 3))[:, :3, 3]
    np.testing.assert_allclose(held, tcp_positions(nominal, q), atol=2e-3)
    r = client.post("/v1/compensation", json={**body, "payload_kg": [1.0, -1.0, 0.0]})
    assert r.status_code == 422


def test_selection_with_payloads_and_compliance(client: TestClient) -> None:
    model = load_example("puma560")
    limits = model.joint_limits_deg()
    q = np.random.default_rng(2).uniform(limits[:, 0], limits[:, 1], (60, 6))
    candidates = [{"id": f"c{i}", "q": q[i].tolist(), "payload_kg": [0.0, 10.0]} for i in range(60)]
    body = {
        "robot": model.to_dict(),
        "candidates": candidates,
        "count": 20,
        "compliance": True,
        "noise": {"position_mm": 0.02},
    }
    r = client.post("/v1/selections", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert "j2.compliance" in out["parameters"] and "j1.compliance" in out["unidentifiable"]
    assert all(p["payload_kg"] == [0.0, 10.0] for p in out["poses"])
    # The plan measures every pose under each payload; simulating the plan on a compliant
    # "real" robot and calibrating it with compliance recovers the compliances.
    plan = client.get(f"/v1/selections/{out['id']}/plan.csv").text.splitlines()
    assert plan[0].endswith(",payload_kg") and len(plan) == 1 + 2 * 20
    assert plan[1].startswith(out["poses"][0]["id"] + ".p1,") and plan[2].endswith(",10.0")
    real = _compliant(load_example("puma560", "real"))
    sim = client.post(
        "/v1/simulations",
        json={
            "robot": model.to_dict(),
            "real": real.to_dict(),
            "selection_id": out["id"],
            "noise": {"position_mm": 0.02},
            "seed": 4,
        },
    )
    assert sim.status_code == 200, sim.text
    measured = sim.json()["measurements"]
    assert len(measured) == 40 and [m.get("payload_kg") for m in measured[:2]] == [0.0, 10.0]
    cal = client.post(
        "/v1/calibrations",
        json={
            "robot": model.to_dict(),
            "measurements": measured,
            "noise": {"position_mm": 0.02},
            "compliance": True,
        },
    ).json()
    est = {e["name"]: e for e in cal["estimates"]}
    assert abs(est["j2.compliance"]["estimate"] - COMPLIANCE[1]) <= 4 * est["j2.compliance"]["std"]
    ragged = [dict(candidates[0], payload_kg=[10.0]), *candidates[1:]]
    r = client.post("/v1/selections", json={**body, "candidates": ragged})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "candidates", 0, "payload_kg"]
    bare = [{k: v for k, v in c.items() if k != "payload_kg"} for c in candidates]
    r = client.post("/v1/selections", json={**body, "candidates": bare})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "compliance"
