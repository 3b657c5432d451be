"""/v1/simulations: measurements of a "real" robot (given, stored, the example's, or drawn),
checked against forward kinematics of the returned truth, and usable by both uploads."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from core.kinematics import tcp_positions
from core.robot import load_example
from core.simulation import Perturbation, perturbed_robot

from .helpers import candidates, model_of, position_rms

NOMINAL = load_example("seed")


def test_noise_free_values_are_the_real_robots_tcp(client: TestClient) -> None:
    poses = candidates(client, 30, "position", seed=2)
    body = {"robot_id": "seed", "poses": poses, "perturbation": {"length_mm": 1.0, "seed": 3}}
    r = client.post("/v1/simulations", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    real = model_of(out["real"])
    expected = perturbed_robot(NOMINAL, Perturbation(1.0, 0.05, 3))
    np.testing.assert_allclose(real.parameter_vector(), expected.parameter_vector(), atol=1e-12)
    q = np.array([p["q"] for p in poses])
    values = np.array([m["value"] for m in out["measurements"]])
    np.testing.assert_allclose(values, tcp_positions(expected, q), atol=1e-9)
    assert [m["id"] for m in out["measurements"]] == [p["id"] for p in poses]
    assert out["gross"] == [] and out["noise"] is None
    # The example robot's own 'real' variant is the default truth.
    default = client.post("/v1/simulations", json={"robot_id": "seed", "poses": poses}).json()
    assert model_of(default["real"]) == load_example("seed", "real")


def test_a_selection_simulated_as_csv_calibrates_by_upload(client: TestClient) -> None:
    cands = candidates(client, 150, "xyz", seed=5)
    sel = client.post(
        "/v1/selections", json={"robot_id": "seed", "candidates": cands, "count": 60}
    ).json()
    body = {
        "robot_id": "seed",
        "selection_id": sel["id"],
        "noise": {"position_mm": 0.02},
        "gross_errors": {"count": 2, "size_mm": 3.0},
        "seed": 4,
    }
    as_json = client.post("/v1/simulations", json=body).json()
    assert len(as_json["gross"]) == 2
    assert [m["id"] for m in as_json["measurements"]] == [p["id"] for p in sel["poses"]]
    exact = tcp_positions(load_example("seed", "real"), np.array([p["q"] for p in sel["poses"]]))
    axis = np.array(["xyz".index(p["measure"]) for p in sel["poses"]])
    err = np.array([m["value"] for m in as_json["measurements"]]) - exact[np.arange(60), axis]
    gross = np.isin([p["id"] for p in sel["poses"]], as_json["gross"])
    np.testing.assert_allclose(np.abs(err[gross]), 3.0, atol=0.1)
    assert np.max(np.abs(err[~gross])) < 0.1
    csv = client.post("/v1/simulations", json={**body, "format": "csv"})
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    cal = client.post(
        "/v1/calibrations/csv",
        data={"robot_id": "seed", "robust": "cauchy", "noise_position_mm": "0.02"},
        files={"file": ("measured.csv", csv.text, "text/csv")},
    )
    assert cal.status_code == 200, cal.text
    result = cal.json()
    assert [r["id"] for r in result["residuals"]] == [p["id"] for p in sel["poses"]]
    assert sorted(result["outliers"]) == sorted(as_json["gross"])
    assert position_rms(model_of(result["robot"]), load_example("seed", "real")) < 0.1


def test_simulation_errors_name_the_problem(client: TestClient) -> None:
    poses = candidates(client, 5, "x")

    def error(body: dict, code: int = 422) -> str:
        r = client.post("/v1/simulations", json=body)
        assert r.status_code == code, r.text
        detail = r.json()["detail"]
        return detail if isinstance(detail, str) else detail[0]["msg"]

    assert "exactly one of 'poses' and 'selection_id'" in error({"robot_id": "seed"})
    both = {"robot_id": "seed", "poses": poses, "real_robot_id": "seed", "perturbation": {}}
    assert "at most one" in error(both)
    inline = {"robot": NOMINAL.to_dict(), "poses": poses}
    assert "'perturbation'" in error(inline)
    assert "only 5 measurements" in error(
        {"robot_id": "seed", "poses": poses, "gross_errors": {"count": 6}}
    )
    assert "no stored selection" in error({"robot_id": "seed", "selection_id": "zz"}, 404)
    short = {**NOMINAL.to_dict(), "joints": NOMINAL.to_dict()["joints"][:5]}
    assert "5 joints, the nominal 6" in error({"robot_id": "seed", "poses": poses, "real": short})
