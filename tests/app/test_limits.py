"""Poses outside the joint limits are refused by every route that takes poses (422 naming the
pose and the joint) unless the request allows them; radians given as degrees are named in a
warning; a calibration that does not fit lists what to check and is not stored as a robot."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from core.robot import load_example

from .helpers import candidates, jig_measurements

NOMINAL = load_example("seed")
INSIDE = [10.0, 20.0, 30.0, 0.0, 40.0, 0.0]
Q2_170 = [10.0, 170.0, 30.0, 0.0, 40.0, 0.0]  # joint 2's limits are ±120°


def _detail(r) -> dict:
    assert r.status_code == 422, r.text
    return r.json()["detail"][0]


def _poses(measure: str = "position") -> list[dict]:
    return [
        {"id": "a", "q": INSIDE, "measure": measure},
        {"id": "b", "q": Q2_170, "measure": measure},
    ]


@pytest.mark.parametrize(
    ("path", "body", "loc"),
    [
        ("/v1/fk", {"robot_id": "seed", "q": [INSIDE, [0, 500, 0, 0, 0, 0]]}, ["q", 1, 1]),
        ("/v1/observability", {"robot_id": "seed", "poses": _poses()}, ["poses", 1, "q", 1]),
        (
            "/v1/selections",
            {"robot_id": "seed", "candidates": _poses(), "count": 1},
            ["candidates", 1, "q", 1],
        ),
        ("/v1/simulations", {"robot_id": "seed", "poses": _poses()}, ["poses", 1, "q", 1]),
    ],
)
def test_poses_outside_the_limits_are_refused_unless_allowed(client, path, body, loc):
    d = _detail(client.post(path, json=body))
    assert d["loc"] == ["body", *loc]
    assert "q2 = " in d["msg"] and "[-120, 120]" in d["msg"] and "allow_outside_limits" in d["msg"]
    if path != "/v1/fk":
        assert "pose 'b'" in d["msg"]
    allowed = client.post(path, json={**body, "allow_outside_limits": True})
    assert allowed.status_code in (200, 422), allowed.text
    if allowed.status_code == 422:  # refused for another reason (e.g. too few rows), not limits
        assert "limits" not in allowed.json()["detail"][0]["msg"]


def test_calibrations_refuse_measurements_outside_the_limits(client: TestClient) -> None:
    meas = jig_measurements(candidates(client, 40, "xyz", seed=2), 0.02, seed=1)
    meas[7]["q"] = [meas[7]["q"][0], 170.0, *meas[7]["q"][2:]]
    body = {"robot_id": "seed", "measurements": meas, "noise": {"position_mm": 0.02}}
    d = _detail(client.post("/v1/calibrations", json=body))
    assert d["loc"] == ["body", "measurements", 7, "q", 1] and f"'{meas[7]['id']}'" in d["msg"]
    from core.measurement_io import format_measurements_csv
    from core.measurement_set import MeasurementSet

    ms = MeasurementSet.from_lists([m["q"] for m in meas], [m["measure"] for m in meas],
                                   [m["value"] for m in meas])  # fmt: skip
    text = format_measurements_csv(ms, ids=[m["id"] for m in meas])
    upload = {"file": ("m.csv", text, "text/csv")}
    d = _detail(client.post("/v1/calibrations/csv", data={"robot_id": "seed"}, files=upload))
    assert d["loc"][:2] == ["body", "file"] and "(line 9)" in d["msg"]
    r = client.post(
        "/v1/calibrations/csv",
        data={"robot_id": "seed", "allow_outside_limits": "true"},
        files=upload,
    )
    assert r.status_code == 200, r.text


def test_radians_given_as_degrees_are_named_and_the_misfit_is_not_stored(client) -> None:
    """Readings in radians: every angle within ±π. The warning says so; the fit cannot
    explain the data, so the answer lists what to check and stores no calibrated robot."""
    poses = candidates(client, 60, "position", seed=8)
    meas = jig_measurements(poses, 0.02, seed=2)
    for m in meas:
        m["q"] = np.radians(m["q"]).tolist()
    body = {"robot_id": "seed", "measurements": meas, "noise": {"position_mm": 0.02}}
    out = client.post("/v1/calibrations", json=body).json()
    text = " ".join(out["warnings"])
    assert "look like radians" in text
    assert "does not fit the measurements" in text
    for cause in ("units", "joint order", "measure frame", "the robot"):
        assert cause in text, cause
    assert out["robot_id"] is None and "not stored as a robot" in text
    # A robot whose limits look like radians: a pose in degrees is refused, saying so.
    robot = NOMINAL.to_dict()
    for joint in robot["joints"]:
        joint["min"], joint["max"] = -2.97, 2.97
    far = [{"id": "x", "q": [90.0] * 6, "measure": "pose"}]
    d = _detail(client.post("/v1/fk", json={"robot": robot, "q": [[90.0] * 6]}))
    assert "the robot's limits look like radians" in d["msg"]
    body = {"robot": robot, "candidates": far * 1, "count": 1}
    assert "look like radians" in _detail(client.post("/v1/selections", json=body))["msg"]


def test_a_calibration_that_did_not_converge_is_not_stored_as_a_robot(client) -> None:
    meas = jig_measurements(candidates(client, 60, "position", seed=3), 0.02, seed=1)
    body = {"robot_id": "seed", "measurements": meas, "max_iterations": 1, "robust": "none"}
    out = client.post("/v1/calibrations", json=body).json()
    assert out["converged"] is False and out["robot_id"] is None
    assert any("did not converge" in w for w in out["warnings"])
    good = client.post("/v1/calibrations", json={**body, "max_iterations": 100}).json()
    assert good["converged"] and good["robot_id"] == f"cal-{good['id']}"
    assert client.get(f"/v1/robots/{good['robot_id']}").status_code == 200


def test_a_suspect_calibration_is_stored_and_says_what_to_check(client) -> None:
    """σ stated 4× too small, least squares: the verdict is suspect, not failed (core.verdict
    is the one judge), so the calibrated robot is stored, with the usual causes to check.
    (Under the robust default most measurements would be flagged: failed, not stored.)"""
    meas = jig_measurements(candidates(client, 60, "position", seed=3), 0.02, seed=1)
    noise = {"position_mm": 0.005}
    body = {"robot_id": "seed", "measurements": meas, "noise": noise, "robust": "none"}
    out = client.post("/v1/calibrations", json=body).json()
    assert out["verdict"]["grade"] == "suspect"
    assert out["robot_id"] == f"cal-{out['id']}"
    assert any("the noise figure" in w for w in out["warnings"])
    assert client.get(f"/v1/robots/{out['robot_id']}").status_code == 200
    robust = client.post("/v1/calibrations", json={**body, "robust": "cauchy"}).json()
    assert robust["verdict"]["grade"] == "failed" and robust["robot_id"] is None
    assert any("not stored as a robot" in w for w in robust["warnings"])
