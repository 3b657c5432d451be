"""/v1/robots with URDF: import, joint names, FK, export (URDF, DH CSV), malformed → 422."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from core.kinematics import forward_kinematics
from core.robot import Joint, RobotModel, load_example
from core.urdf import robot_from_urdf

DATA = Path(__file__).resolve().parents[2] / "core" / "data"
UR10 = (DATA / "ur10.urdf").read_text()


def test_import_keeps_names_and_fk_is_the_tip_link_in_the_base_link(client: TestClient) -> None:
    r = client.post(
        "/v1/robots",
        json={"urdf": UR10, "tip_link": "tool0", "tool": {"z": 100}, "id": "ur10-cell"},
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["name"] == "ur10" and body["convention"] == "urdf"
    assert body["joint_names"]["j2"] == "shoulder_lift_joint"
    assert (body["base_link"], body["tip_link"]) == ("base_link", "tool0")
    q = np.random.default_rng(0).uniform(-170, 170, (5, 6))
    r = client.post("/v1/fk", json={"robot_id": "ur10-cell", "q": q.tolist()})
    assert r.status_code == 200, r.text
    # the tool (mm) is in the tip_link frame: 100 mm along tool0's z
    tip = forward_kinematics(robot_from_urdf(UR10, tip_link="tool0"), q)
    got = np.array([[f[k] for k in ("x", "y", "z")] for f in r.json()["frames"]])
    np.testing.assert_allclose(got, tip[:, :3, 3] + 100 * tip[:, :3, 2], atol=1e-9)
    # the stored JSON is a Robot: it works inline too
    inline = {
        k: v for k, v in body.items() if k not in ("id", "source", "created_at", "joint_names")
    }
    r2 = client.post("/v1/fk", json={"robot": inline, "q": q.tolist()})
    assert r2.status_code == 200 and r2.json() == r.json()


def test_export_urdf_of_dh_urdf_and_calibrated_robots(client: TestClient) -> None:
    for robot_id in ("seed", "iiwa14", "puma560_track"):
        r = client.get(f"/v1/robots/{robot_id}/urdf")
        assert r.status_code == 200 and r.headers["content-type"].startswith("application/xml")
        assert "observa_tcp" in r.text and "<robot" in r.text
    assert 'name="iiwa_link_ee"' in client.get("/v1/robots/iiwa14/urdf").text
    assert client.get("/v1/robots/nope/urdf").status_code == 404


def test_dh_table_csv_for_dh_robots_only(client: TestClient) -> None:
    r = client.get("/v1/robots/seed/dh.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert r.text.splitlines()[0].startswith("joint,type,theta_deg")
    assert len(r.text.splitlines()) == 7
    r = client.get("/v1/robots/iiwa14/dh.csv")
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["path", "robot_id"]


def test_prismatic_dh_robot_and_standard_dh_over_http(client: TestClient) -> None:
    track = RobotModel(
        "track",
        "dh",
        (Joint(alpha=-90, type="prismatic", min=0, max=1500), Joint(a=400), Joint(a=300)),
    )
    r = client.post("/v1/robots", json={**track.to_dict(), "id": "track"})
    assert r.status_code == 200, r.text
    assert r.json()["joints"][0]["type"] == "prismatic"
    r = client.post("/v1/candidates", json={"robot_id": "track", "count": 64, "seed": 1})
    assert r.status_code == 200, r.text
    q = np.array([c["q"] for c in r.json()["candidates"]])
    assert q[:, 0].min() >= 0 and q[:, 0].max() <= 1500 and q[:, 0].max() > 360
    r = client.post("/v1/fk", json={"robot_id": "track", "q": q[:3].tolist()})
    got = np.array([[f["x"], f["y"], f["z"]] for f in r.json()["frames"]])
    np.testing.assert_allclose(got, forward_kinematics(track, q[:3])[:, :3, 3], atol=1e-9)
    no_limits = track.to_dict()
    del no_limits["joints"][0]["min"]
    r = client.post("/v1/robots", json=no_limits)
    assert r.status_code == 422 and "prismatic" in r.text


def _doc(body: str, links: int = 3) -> str:
    names = "".join(f'<link name="l{i}"/>' for i in range(links))
    return f'<robot name="t">{names}{body}</robot>'


def _j(name: str, kind: str, parent: str, child: str, extra: str = "") -> str:
    limit = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f"{limit}{extra}</joint>"
    )


@pytest.mark.parametrize(
    "payload, field, words",
    [
        ({"urdf": "<robot name='t'><link name='l0'>"}, "urdf", "not well-formed XML"),
        (
            {"urdf": _doc(_j("a", "revolute", "l1", "l2") + _j("b", "revolute", "l2", "l1"))},
            "urdf",
            "cycle through link 'l1'",
        ),
        ({"urdf": _doc(_j("a", "revolute", "l0", "l7"))}, "urdf", "'l7'"),
        (
            {"urdf": _doc(_j("a", "revolute", "l0", "l1") + _j("b", "revolute", "l0", "l2"))},
            "tip_link",
            "branches at link 'l0'",
        ),
        (
            {
                "urdf": _doc(
                    _j("a", "revolute", "l0", "l1")
                    + _j("b", "revolute", "l1", "l2", '<mimic joint="a"/>')
                )
            },
            "urdf",
            "joint 'b' has a <mimic>",
        ),
        (
            {"urdf": _doc(_j("a", "revolute", "l0", "l1", '<origin xyz="0 NaN 0"/>'), 2)},
            "urdf",
            "joint 'a' origin xyz",
        ),
        (
            {"urdf": _doc(_j("a", "revolute", "l0", "l1") + "<!--" + "x" * 5_000_000 + "-->", 2)},
            "urdf",
            "bytes",
        ),
        ({"urdf": UR10, "tip_link": "nowhere"}, "tip_link", "'nowhere'"),
        ({"urdf": _doc(_j("a", "floating", "l0", "l1"), 2)}, "urdf", "joint 'a' is floating"),
    ],
)
def test_malformed_urdf_is_422_naming_the_element(client: TestClient, payload, field, words):
    r = client.post("/v1/robots", json=payload)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"][0]
    assert detail["loc"] == ["body", field] and words in detail["msg"], detail


def test_calibrated_urdf_robot_round_trips_as_json_and_urdf(client: TestClient) -> None:
    real = load_example("iiwa14", "real")
    r = client.post("/v1/robots", json={**real.to_dict(), "id": "iiwa-real"})
    assert r.status_code == 200, r.text
    stored = client.get("/v1/robots/iiwa-real").json()
    assert stored["urdf"] == real.urdf.document
    exported = client.get("/v1/robots/iiwa-real/urdf").text
    again = robot_from_urdf(exported, base_link="iiwa_link_0", tip_link="observa_tcp")
    q = np.random.default_rng(2).uniform(-90, 90, (10, 7))
    np.testing.assert_allclose(
        forward_kinematics(again, q)[:, :3, 3],
        forward_kinematics(RobotModel.from_dict({**real.to_dict(), "base": {}}), q)[:, :3, 3],
        atol=1e-9,
    )
