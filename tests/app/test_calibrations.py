"""/v1/calibrations: JSON and CSV variants, stored results, the report route, and errors."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from core.robot import load_example

from .helpers import candidates, jig_measurements, model_of, position_rms


def test_noise_free_tracker_data_recover_the_real_robot(client: TestClient) -> None:
    poses = candidates(client, 40, "position", seed=5)
    meas = jig_measurements(poses, 0.0, seed=1)
    r = client.post("/v1/calibrations", json={"robot_id": "seed", "measurements": meas})
    assert r.status_code == 200, r.text
    cal = r.json()
    assert cal["converged"] and cal["rms_after_mm"] < 1e-6 < cal["rms_before_mm"]
    real = load_example("seed", "real")
    assert position_rms(model_of(cal["robot"]), real) < 1e-4
    assert [x["id"] for x in cal["residuals"]] == [m["id"] for m in meas]
    assert len(cal["estimates"]) == len(cal["parameters"])
    assert cal["nominal"] == load_example("seed").to_dict()
    assert cal["indices"]["O1"] > 0
    # Stored: the result, and the calibrated model under robot_id.
    assert client.get(f"/v1/calibrations/{cal['id']}").json() == cal
    stored = client.get(f"/v1/robots/{cal['robot_id']}").json()
    assert stored["source"] == "calibration" and stored["joints"] == cal["robot"]["joints"]
    assert cal["id"] in [x["id"] for x in client.get("/v1/calibrations").json()["items"]]


def test_robust_loss_flags_the_gross_errors(client: TestClient) -> None:
    poses = candidates(client, 60, "position", seed=6)
    meas = jig_measurements(poses, 0.01, seed=2)
    for i in (7, 30):
        meas[i]["value"] = [v + 5.0 for v in meas[i]["value"]]
    body = {
        "robot_id": "seed",
        "measurements": meas,
        "robust": "huber",
        "noise": {"position_mm": 0.01},
    }
    cal = client.post("/v1/calibrations", json=body).json()
    # Both gross errors are flagged (Huber's bounded influence may flag an inlier or two more).
    assert {meas[7]["id"], meas[30]["id"]} <= set(cal["outliers"])
    assert len(cal["outliers"]) <= 4
    flagged = [r["id"] for r in cal["residuals"] if r["outlier"]]
    assert flagged == cal["outliers"]


def test_validation_set_gives_validation_rms(client: TestClient) -> None:
    poses = candidates(client, 50, "position", seed=7)
    meas = jig_measurements(poses, 0.0, seed=3)
    body = {"robot_id": "seed", "measurements": meas[:40], "validation": meas[40:]}
    cal = client.post("/v1/calibrations", json=body).json()
    assert cal["validation_rms_mm"] < 1e-4 < cal["validation_rms_before_mm"]


def _error(r) -> dict:
    assert r.status_code == 422, r.text
    return r.json()["detail"][0]


def test_calibration_errors_name_the_field(client: TestClient) -> None:
    poses = candidates(client, 10, "position")
    meas = jig_measurements(poses, 0.0, seed=1)
    bad = [dict(m) for m in meas]
    bad[2]["value"] = [1.0]
    d = _error(client.post("/v1/calibrations", json={"robot_id": "seed", "measurements": bad}))
    assert "measurements[2].value" in d["msg"] and "3 numbers" in d["msg"]
    bad = [dict(m) for m in meas]
    bad[4]["q"] = bad[4]["q"] + [0.0]
    d = _error(client.post("/v1/calibrations", json={"robot_id": "seed", "measurements": bad}))
    assert d["loc"] == ["body", "measurements", 4, "q"]
    bad = [dict(m) for m in meas]
    bad[5]["id"] = bad[1]["id"]
    d = _error(client.post("/v1/calibrations", json={"robot_id": "seed", "measurements": bad}))
    assert d["loc"] == ["body", "measurements", 5, "id"]
    d = _error(
        client.post(
            "/v1/calibrations",
            json={"robot_id": "seed", "measurements": meas, "parameters": ["j1.gamma"]},
        )
    )
    assert "j1.gamma" in d["msg"]
    d = _error(
        client.post(
            "/v1/calibrations", json={"robot_id": "seed", "measurements": meas, "robust": "tukey"}
        )
    )
    assert d["loc"] == ["body", "robust"]
    assert client.get("/v1/calibrations/nope").status_code == 404
    assert client.get("/v1/calibrations/nope/report").status_code == 404


def test_report_page(client: TestClient) -> None:
    pytest.importorskip("app.report", reason="app.report (issue 6) not present yet")
    poses = candidates(client, 40, "position", seed=5)
    meas = jig_measurements(poses, 0.01, seed=1)
    cal = client.post("/v1/calibrations", json={"robot_id": "seed", "measurements": meas}).json()
    r = client.get(f"/v1/calibrations/{cal['id']}/report")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "<html" in r.text.lower()


def test_residuals_shrink(client: TestClient) -> None:
    poses = candidates(client, 40, "xyz", seed=8)
    meas = jig_measurements(poses, 0.02, seed=4)
    cal = client.post(
        "/v1/calibrations",
        json={"robot_id": "seed", "measurements": meas, "noise": {"position_mm": 0.02}},
    ).json()
    before = np.array([r["before_mm"] for r in cal["residuals"]])
    after = np.array([r["after_mm"] for r in cal["residuals"]])
    np.testing.assert_allclose(np.sqrt(np.mean(before**2)), cal["rms_before_mm"], rtol=1e-9)
    np.testing.assert_allclose(np.sqrt(np.mean(after**2)), cal["rms_after_mm"], rtol=1e-9)
    assert cal["rms_after_mm"] < 0.1 < cal["rms_before_mm"]


def test_csv_upload_gives_the_same_calibration_as_json(client: TestClient) -> None:
    from core.measurement_io import format_measurements_csv
    from core.measurement_set import MeasurementSet

    poses = candidates(client, 36, "xyz", seed=9)
    meas = jig_measurements(poses, 0.02, seed=5)
    for m in meas:
        m.pop("id")
    ms = MeasurementSet.from_lists(
        [m["q"] for m in meas], [m["measure"] for m in meas], [m["value"] for m in meas]
    )
    text = format_measurements_csv(ms)
    form = {"robot_id": "seed", "noise_position_mm": "0.02"}  # both: the default loss
    r = client.post(
        "/v1/calibrations/csv", data=form, files={"file": ("jig.csv", text, "text/csv")}
    )
    assert r.status_code == 200, r.text
    from_csv = r.json()
    from_json = client.post(
        "/v1/calibrations",
        json={"robot_id": "seed", "measurements": meas, "noise": {"position_mm": 0.02}},
    ).json()
    np.testing.assert_allclose(from_csv["rms_after_mm"], from_json["rms_after_mm"], rtol=1e-9)
    assert [e["name"] for e in from_csv["estimates"]] == [e["name"] for e in from_json["estimates"]]
    assert client.get(f"/v1/calibrations/{from_csv['id']}").json() == from_csv


def test_csv_errors_name_line_and_column(client: TestClient) -> None:
    text = "q1,q2,q3,q4,q5,q6,measure,value1\n0,0,0,0,0,0,x,abc\n"
    r = client.post(
        "/v1/calibrations/csv",
        data={"robot_id": "seed"},
        files={"file": ("bad.csv", text, "text/csv")},
    )
    d = _error(r)
    assert d["loc"] == ["body", "file"] and "line 2" in d["msg"] and "value1" in d["msg"]
    text = "q1,q2,q3,measure,value1\n0,0,0,x,1\n"
    d = _error(
        client.post(
            "/v1/calibrations/csv",
            data={"robot_id": "seed"},
            files={"file": ("bad.csv", text, "text/csv")},
        )
    )
    assert "3 joint columns" in d["msg"]
    d = _error(
        client.post(
            "/v1/calibrations/csv",
            data={"robot_id": "seed"},
            files={"file": ("bad.csv", b"\xff\xfe\x00", "text/csv")},
        )
    )
    assert "UTF-8" in d["msg"]
    r = client.post(
        "/v1/calibrations/csv",
        data={"robot_id": "zzz"},
        files={"file": ("a.csv", "q1\n", "text/csv")},
    )
    assert r.status_code == 404
    r = client.post("/v1/calibrations/csv", data={"robot_id": "seed"})
    assert r.status_code == 422


def test_the_default_loss_flags_a_gross_error(client: TestClient) -> None:
    """One 2 mm blunder among 60 jig readings: by default it is flagged (robust), the inlier
    RMS and reduced χ² are reported beside the all-measurement RMS, and the model is as good
    as without the blunder; plain least squares is still there on request, and its warning
    points at the default, not at another loss."""
    poses = candidates(client, 60, "xyz", seed=12)
    meas = jig_measurements(poses, 0.02, seed=3)
    meas[17]["value"] = [meas[17]["value"][0] + 2.0]
    body = {"robot_id": "seed", "measurements": meas, "noise": {"position_mm": 0.02}}
    out = client.post("/v1/calibrations", json=body).json()
    assert out["robust"] == "cauchy" and meas[17]["id"] in out["outliers"]
    assert len(out["outliers"]) <= 2  # the blunder, and at most one 3σ false alarm
    assert out["rms_after_inliers_mm"] < 0.03 < out["rms_after_mm"]
    assert 0.3 < out["reduced_chi2"] < 3.0
    real = load_example("seed", "real")
    assert position_rms(model_of(out["robot"]), real) < 0.1
    plain = client.post("/v1/calibrations", json={**body, "robust": "none"}).json()
    assert plain["outliers"] == [] and plain["rms_after_mm"] > 0.1
    assert any("robust='cauchy' (the service's default)" in w for w in plain["warnings"])
    assert not any("huber" in w for w in plain["warnings"])


def test_csv_upload_refuses_unknown_form_fields(client: TestClient) -> None:
    """A mistyped option is refused by name, as JSON refuses extra keys (never dropped)."""
    text = "q1,q2,q3,q4,q5,q6,measure,value1\n0,0,0,0,0,0,x,1\n"
    r = client.post(
        "/v1/calibrations/csv",
        data={"robot_id": "seed", "noise_mm": "0.02", "zzz": "1"},
        files={"file": ("a.csv", text, "text/csv")},
    )
    d = _error(r)
    assert d["loc"] == ["body", "noise_mm"]
    assert "'noise_mm'" in d["msg"] and "'zzz'" in d["msg"]
    assert "did you mean 'noise_position_mm'" in d["msg"] and "robot_id" in d["msg"]


def test_verdict_validation_and_selection_in_the_response(client: TestClient) -> None:
    poses = candidates(client, 60, "position", seed=5)
    meas = jig_measurements(poses, 0.02, seed=1)
    body = {"robot_id": "seed", "measurements": meas, "noise": {"position_mm": 0.02}}
    cal = client.post("/v1/calibrations", json=body).json()
    assert cal["verdict"]["grade"] == "good", cal["verdict"]["reasons"]
    assert cal["findings"] == [] and len(cal["verdict"]["reasons"]) == len(cal["verdict"]["checks"])
    val = cal["validation"]  # no validation set: 5-fold cross-validation
    assert val["source"] == "cross_validation" and val["folds"] == 5
    assert cal["rms_after_mm"] < val["rms_after_mm"] < val["rms_before_mm"]
    assert cal["model_selection"][0]["action"] == "start"
    assert client.get(f"/v1/calibrations/{cal['id']}").json()["verdict"] == cal["verdict"]
    held = client.post("/v1/calibrations", json={**body, "holdout": 0.25, "seed": 2}).json()
    assert held["validation"]["source"] == "holdout"
    assert held["validation"]["n_measurements"] == 15 and held["n_measurements"] == 45
    assert len(held["residuals"]) == 45
    assert {r["id"] for r in held["residuals"]} < {m["id"] for m in meas}


def test_misconfigured_joint_units_are_found(client: TestClient) -> None:
    poses = candidates(client, 60, "position", seed=5)
    meas = jig_measurements(poses, 0.02, seed=1)
    for m in meas:
        m["q"] = [float(np.radians(v)) for v in m["q"]]
    body = {"robot_id": "seed", "measurements": meas, "noise": {"position_mm": 0.02}}
    cal = client.post("/v1/calibrations", json=body).json()
    assert [f["code"] for f in cal["findings"]] == ["joint_radians"]
    assert cal["warnings"][0] == cal["findings"][0]["message"]
    assert cal["verdict"]["grade"] in ("suspect", "failed")


@pytest.mark.parametrize(
    ("extra", "field"), [({"holdout": 1.5}, "holdout"), ({"folds": 1}, "folds")]
)
def test_bad_validation_options_are_422(client: TestClient, extra, field) -> None:
    poses = candidates(client, 30, "position", seed=5)
    meas = jig_measurements(poses, 0.0, seed=1)
    r = client.post("/v1/calibrations", json={"robot_id": "seed", "measurements": meas, **extra})
    assert r.status_code == 422 and field in r.text
