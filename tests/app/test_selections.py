"""/v1/selections: the engine's answer through HTTP, stored and read back; errors are 422."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from core.jacobian import error_propagation
from core.robot import load_example

from .helpers import candidates


def test_selection_is_consistent_stored_and_readable(client: TestClient) -> None:
    cands = candidates(client, 200, "pose")
    body = {
        "robot_id": "seed",
        "candidates": cands,
        "count": 12,
        "method": "exchange",
        "required": ["c5"],
        "seed": 3,
    }
    r = client.post("/v1/selections", json=body)
    assert r.status_code == 200, r.text
    sel = r.json()
    assert len(sel["selected"]) == 12 and len(set(sel["selected"])) == 12
    assert "c5" in sel["selected"]
    assert [cands[i]["id"] for i in sel["selected_index"]] == sel["selected"]
    # The reported logdet is the selection's ln det(EᵀE) over the identified columns.
    q = np.array([cands[i]["q"] for i in sel["selected_index"]])
    ep = error_propagation(load_example("seed"), q, "pose", sel["parameters"])
    sign, logdet = np.linalg.slogdet(ep.E.T @ ep.E)
    assert sign > 0
    np.testing.assert_allclose(sel["logdet"], logdet, rtol=1e-6)
    np.testing.assert_allclose(sel["indices"]["logdet"], logdet, rtol=1e-6)
    assert client.get(f"/v1/selections/{sel['id']}").json() == sel
    assert sel["id"] in [x["id"] for x in client.get("/v1/selections").json()["items"]]


def test_selection_answers_its_poses_in_measuring_order_and_a_plan(client: TestClient) -> None:
    """The selected poses themselves (id, q, measure), ordered for a short joint path from
    home, and the same as the CSV the calibration upload takes, value cells empty."""
    from core.measurement_io import parse_plan_csv

    cands = candidates(client, 120, "xyz", seed=4)
    body = {"robot_id": "seed", "candidates": cands, "count": 30, "method": "greedy"}
    sel = client.post("/v1/selections", json=body).json()
    by_id = {c["id"]: c for c in cands}
    poses = sel["poses"]
    assert sorted(p["id"] for p in poses) == sorted(sel["selected"])
    for p in poses:
        assert p["q"] == by_id[p["id"]]["q"] and p["measure"] == by_id[p["id"]]["measure"]
    home = np.zeros(6)

    def joint_travel_deg(q_deg: np.ndarray, start_deg: np.ndarray) -> float:
        # the largest joint motion of each move along start -> q_0 -> q_1 -> ...
        path = np.vstack([start_deg[None, :], q_deg])
        return float(np.abs(np.diff(path, axis=0)).max(axis=1).sum())

    travel = joint_travel_deg(np.array([p["q"] for p in poses]), home)
    in_selection_order = joint_travel_deg(np.array([by_id[i]["q"] for i in sel["selected"]]), home)
    assert travel < 0.8 * in_selection_order
    assert client.get(f"/v1/selections/{sel['id']}").json()["poses"] == poses
    r = client.get(f"/v1/selections/{sel['id']}/plan.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert f"plan-{sel['id']}.csv" in r.headers["content-disposition"]
    assert r.text.splitlines()[0] == (
        "id,q1,q2,q3,q4,q5,q6,measure,value1,value2,value3,value4,value5,value6"
    )
    plan = parse_plan_csv(r.text)
    assert list(plan.ids) == [p["id"] for p in poses]
    np.testing.assert_array_equal(plan.q_deg, [p["q"] for p in poses])
    assert list(plan.kinds) == [p["measure"] for p in poses] and np.all(np.isnan(plan.values))
    assert client.get("/v1/selections/nope/plan.csv").status_code == 404


def test_exchange_is_no_worse_than_greedy_and_beats_random(client: TestClient) -> None:
    cands = candidates(client, 150, "xyz")
    runs = {}
    for method in ("greedy", "exchange"):
        body = {"robot_id": "seed", "candidates": cands, "count": 40, "method": method}
        r = client.post("/v1/selections", json=body)
        assert r.status_code == 200, r.text
        runs[method] = r.json()
    assert runs["exchange"]["logdet"] >= runs["greedy"]["logdet"] - 1e-9
    names = runs["greedy"]["parameters"]
    rng = np.random.default_rng(0)
    all_q = np.array([c["q"] for c in cands])
    kinds = np.array([c["measure"] for c in cands])
    for _ in range(20):
        pick = rng.choice(len(cands), size=40, replace=False)
        E = error_propagation(load_example("seed"), all_q[pick], list(kinds[pick]), names).E
        assert np.linalg.slogdet(E.T @ E)[1] < runs["greedy"]["logdet"]


def test_time_limit_is_passed_and_capped(make_client, monkeypatch) -> None:
    import app.routers.selections

    seen = {}
    real = app.routers.selections.select_poses

    def spy(*args, **kwargs):
        seen["time_limit_s"] = kwargs["time_limit_s"]
        return real(*args, **kwargs)

    monkeypatch.setattr(app.routers.selections, "select_poses", spy)
    client = make_client(max_time_limit_s=5.0)
    cands = candidates(client, 60, "pose")
    base = {"robot_id": "seed", "candidates": cands, "count": 8, "method": "greedy"}
    assert client.post("/v1/selections", json={**base, "time_limit_s": 2}).status_code == 200
    assert seen["time_limit_s"] == 2
    assert client.post("/v1/selections", json={**base, "time_limit_s": 50}).status_code == 200
    assert seen["time_limit_s"] == 5.0
    assert client.post("/v1/selections", json=base).status_code == 200
    assert seen["time_limit_s"] == 5.0


def _error(r) -> dict:
    assert r.status_code == 422, r.text
    return r.json()["detail"][0]


def test_selection_errors_name_the_problem(client: TestClient) -> None:
    cands = candidates(client, 30, "position")
    base = {"robot_id": "seed", "candidates": cands, "count": 10, "method": "greedy"}
    d = _error(client.post("/v1/selections", json={**base, "count": 31}))
    assert d["loc"] == ["body", "count"] and "31" in d["msg"]
    d = _error(client.post("/v1/selections", json={**base, "required": ["c1", "zz"]}))
    assert d["loc"] == ["body", "required", 1] and "zz" in d["msg"]
    dup = [dict(c) for c in cands]
    dup[3]["id"] = "c1"
    d = _error(client.post("/v1/selections", json={**base, "candidates": dup}))
    assert d["loc"] == ["body", "candidates", 3, "id"]
    d = _error(client.post("/v1/selections", json={**base, "parameters": ["j1.theta", "j7.a"]}))
    assert "j7.a" in d["msg"]
    # Position-only data cannot identify the tool's orientation.
    d = _error(client.post("/v1/selections", json={**base, "parameters": ["j2.a", "tool.rx"]}))
    assert "tool.rx" in d["msg"]
    short = [dict(c, q=c["q"][:5]) if i == 4 else c for i, c in enumerate(cands)]
    d = _error(client.post("/v1/selections", json={**base, "candidates": short}))
    assert d["loc"] == ["body", "candidates", 4, "q"]
    d = _error(client.post("/v1/selections", json={**base, "criterion": "Z"}))
    assert d["loc"] == ["body", "criterion"]
    d = _error(client.post("/v1/selections", json={**base, "count": 3}))
    assert d["msg"]  # too few poses to identify the parameters: the engine says so


def test_unknown_selection_is_404(client: TestClient) -> None:
    r = client.get("/v1/selections/0123456789abcdef")
    assert r.status_code == 404 and "0123456789abcdef" in r.json()["detail"]


def test_candidate_limit_is_configurable(make_client) -> None:
    client = make_client(max_candidates=20)
    cands = [{"q": [0.0] * 6}] * 21
    d = _error(
        client.post("/v1/selections", json={"robot_id": "seed", "candidates": cands, "count": 5})
    )
    assert d["loc"] == ["body", "candidates"] and "at most 20" in d["msg"]
    d = _error(client.post("/v1/candidates", json={"robot_id": "seed", "count": 21}))
    assert d["loc"] == ["body", "count"]


def test_time_limit_bounds_the_work(make_client) -> None:
    client = make_client()
    cands = candidates(client, 800, "xyz")
    body = {
        "robot_id": "seed",
        "candidates": cands,
        "count": 60,
        "method": "auto",
        "time_limit_s": 0.3,
        "seed": 2,
    }
    r = client.post("/v1/selections", json=body)
    assert r.status_code == 200, r.text
    sel = r.json()
    assert sel["time_limited"] and sel["status"] == "time_limit"
    assert sel["elapsed_s"] < 3.0
    assert len(sel["selected"]) == 60


def test_any_text_is_a_pose_id(client: TestClient) -> None:
    cands = [
        dict(c, id=f"pose #{i} / cell A") for i, c in enumerate(candidates(client, 30, "pose"))
    ]
    body = {
        "robot_id": "seed",
        "candidates": cands,
        "count": 8,
        "method": "greedy",
        "required": ["pose #3 / cell A"],
    }
    r = client.post("/v1/selections", json=body)
    assert r.status_code == 200, r.text
    assert "pose #3 / cell A" in r.json()["selected"]


# ---------------------------------------------------------------- criterion I (issue 13)
def _work_q(n: int = 25) -> list[list[float]]:
    from core.candidates import generate_candidates

    return generate_candidates(load_example("seed"), n, seed=42).q_deg.tolist()


NOISE = {"position_mm": 0.02, "orientation_deg": 0.01}


def test_criterion_i_predicts_the_work_region_and_certifies_it(client: TestClient) -> None:
    from core.task_space import predicted_rms_mm, prior_information, work_region

    cands = candidates(client, 150, "position")
    work_q = _work_q()
    body = {
        "robot_id": "seed",
        "candidates": cands,
        "count": 12,
        "criterion": "I",
        "work": {"q": work_q},
        "noise": NOISE,
        "accuracy_map": True,
        "seed": 1,
    }
    r = client.post("/v1/selections", json=body)
    assert r.status_code == 200, r.text
    sel = r.json()
    assert sel["criterion"] == "I" and len(sel["selected"]) == 12
    # the figure is the Cramér–Rao prediction over the work poses, recomputed here
    model = load_example("seed")
    q = np.array([cands[i]["q"] for i in sel["selected_index"]])
    X = prior_information(model, q, "position", sel["parameters"], _noise())
    W = work_region(model, np.array(work_q), sel["parameters"]).W
    np.testing.assert_allclose(sel["predicted_rms_mm"], predicted_rms_mm(W, X), rtol=1e-9)
    assert 0 < sel["predicted_rms_lower_mm"] <= sel["predicted_rms_mm"]
    assert sel["efficiency"] == pytest.approx(
        sel["predicted_rms_lower_mm"] / sel["predicted_rms_mm"]
    )
    amap = sel["accuracy_map"]
    assert len(amap["std_after_mm"]) == len(work_q) == sel["n_work_poses"]
    assert all(v is None for v in amap["std_before_mm"])  # nothing measured yet
    assert np.sqrt(np.mean(np.square(amap["std_after_mm"]))) == pytest.approx(
        sel["predicted_rms_mm"]
    )
    assert client.get(f"/v1/selections/{sel['id']}").json() == sel
    png = client.get(f"/v1/selections/{sel['id']}/accuracy.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    # D on the same candidates predicts worse where the robot works
    d = client.post(
        "/v1/selections", json={"robot_id": "seed", "candidates": cands, "count": 12, "seed": 1}
    ).json()
    assert client.get(f"/v1/selections/{d['id']}/accuracy.png").status_code == 404
    qd = np.array([cands[i]["q"] for i in d["selected_index"]])
    Xd = prior_information(model, qd, "position", sel["parameters"], _noise())
    assert predicted_rms_mm(W, Xd) > sel["predicted_rms_mm"]


def _noise():
    from core.measurements import Noise

    return Noise(**NOISE)


def test_criterion_i_target_box_and_measured(client: TestClient) -> None:
    cands = candidates(client, 120, "position")
    base = {"robot_id": "seed", "candidates": cands, "criterion": "I", "noise": NOISE}
    work = {"box": {"min": [200, -300, 200], "max": [600, 300, 700]}, "count": 40, "seed": 0}
    first = client.post("/v1/selections", json={**base, "count": 10, "work": work})
    assert first.status_code == 200, first.text
    target = first.json()["predicted_rms_mm"] * 1.1
    r = client.post("/v1/selections", json={**base, "target_rms_mm": target, "work": work})
    assert r.status_code == 200, r.text
    few = r.json()
    assert few["predicted_rms_mm"] <= target
    assert few["count_lower"] <= few["count"] <= 10
    # next best poses: ten candidates (by id) and one pose object already measured
    ids = [f"c{i}" for i in range(10)]
    measured = [*ids, {"q": cands[10]["q"], "measure": "pose"}]
    r = client.post(
        "/v1/selections",
        json={**base, "count": 5, "work": work, "measured": measured, "accuracy_map": True},
    )
    assert r.status_code == 200, r.text
    nxt = r.json()
    assert not set(ids) & set(nxt["selected"])
    assert nxt["predicted_rms_mm"] < nxt["prior_rms_mm"]
    amap = nxt["accuracy_map"]
    assert all(a <= b for a, b in zip(amap["std_after_mm"], amap["std_before_mm"], strict=True))


def test_criterion_i_errors_name_the_field(client: TestClient) -> None:
    cands = candidates(client, 40, "position")
    work_q = _work_q(5)
    base = {
        "robot_id": "seed",
        "candidates": cands,
        "criterion": "I",
        "count": 8,
        "work": {"q": work_q},
        "noise": NOISE,
    }
    outside = [list(q) for q in work_q]
    outside[2][1] = 150.0  # joint 2 of the seed robot: ±120°
    d = _error(client.post("/v1/selections", json={**base, "work": {"q": outside}}))
    assert d["loc"] == ["body", "work", "q", 2, 1] and "150" in d["msg"]
    d = _error(client.post("/v1/selections", json={**base, "count": None, "target_rms_mm": 0}))
    assert d["loc"] == ["body", "target_rms_mm"]
    d = _error(client.post("/v1/selections", json={**base, "measured": ["c1", "nope"]}))
    assert d["loc"] == ["body", "measured", 1] and "nope" in d["msg"]
    d = _error(client.post("/v1/selections", json={k: v for k, v in base.items() if k != "noise"}))
    assert d["loc"] == ["body", "noise"]
    d = _error(client.post("/v1/selections", json={**base, "count": None, "target_rms_mm": 1e-5}))
    assert d["loc"] == ["body", "target_rms_mm"] and "mm" in d["msg"]
    d = _error(client.post("/v1/selections", json={**base, "work": None}))
    assert "work" in d["msg"]
    d = _error(client.post("/v1/selections", json={**base, "target_rms_mm": 0.1}))
    assert "exactly one" in d["msg"]
    d = _error(client.post("/v1/selections", json={**base, "criterion": "E"}))
    assert "'work' go with criterion 'I' or 'D'" in d["msg"]
    r = client.post("/v1/selections", json={**base, "calibration_id": "nosuchcalibration"})
    assert r.status_code == 404 and "nosuchcalibration" in r.json()["detail"]
    d = _error(client.post("/v1/selections", json={**base, "criterion": "D", "refine": True}))
    assert "'refine' goes with criterion 'I'" in d["msg"]
    far = {"box": {"min": [5e4, 5e4, 5e4], "max": [5.1e4, 5.1e4, 5.1e4]}, "count": 5}
    d = _error(client.post("/v1/selections", json={**base, "work": far}))
    assert d["loc"] == ["body", "work", "box"]


def test_next_best_poses_for_d(client: TestClient) -> None:
    """D on top of measured poses: logdet includes the prior, its bound is certified."""
    cands = candidates(client, 100, "position")
    measured = [f"c{i}" for i in range(12)]
    body = {
        "robot_id": "seed",
        "candidates": cands,
        "count": 6,
        "measured": measured,
        "noise": NOISE,
        "work": {"q": _work_q()},
    }
    r = client.post("/v1/selections", json=body)
    assert r.status_code == 200, r.text
    sel = r.json()
    assert sel["criterion"] == "D" and not set(measured) & set(sel["selected"])
    model = load_example("seed")
    q = np.array([c["q"] for c in cands[:12]] + [cands[i]["q"] for i in sel["selected_index"]])
    E = error_propagation(model, q, "position", sel["parameters"], _noise()).E
    np.testing.assert_allclose(sel["logdet"], np.linalg.slogdet(E.T @ E)[1], rtol=1e-9)
    assert sel["logdet"] <= sel["bound"]["logdet_upper"] + 1e-9
    assert 0 < sel["bound"]["d_efficiency"] <= 1
    assert sel["predicted_rms_mm"] < sel["prior_rms_mm"]


def test_a_stored_calibration_is_the_prior(client: TestClient) -> None:
    """The cell's loop: measure a few, calibrate, ask where to measure next."""
    from .helpers import jig_measurements

    poses = candidates(client, 14, "position", seed=5)
    cal = client.post(
        "/v1/calibrations",
        json={"robot_id": "seed", "measurements": jig_measurements(poses, 0.01, seed=1)},
    )
    assert cal.status_code == 200, cal.text
    cands = candidates(client, 100, "position", seed=9)
    base = {
        "robot_id": "seed",
        "candidates": cands,
        "criterion": "I",
        "count": 6,
        "work": {"q": _work_q()},
        "noise": NOISE,
    }
    by_id = client.post("/v1/selections", json={**base, "calibration_id": cal.json()["id"]})
    assert by_id.status_code == 200, by_id.text
    inline = [{"q": p["q"], "measure": p["measure"]} for p in poses]
    by_poses = client.post("/v1/selections", json={**base, "measured": inline})
    assert by_id.json()["prior_rms_mm"] == pytest.approx(by_poses.json()["prior_rms_mm"])
    assert by_id.json()["selected"] == by_poses.json()["selected"]


def test_same_request_twice_same_selection_with_and_without_a_seed(client: TestClient) -> None:
    # The README's example, smaller (300 candidates, count 30): the default seed is 0 and the
    # search does not depend on the clock unless time_limit_s is reached.
    cands = candidates(client, 300, "xyz", seed=1)
    body = {
        "robot_id": "seed",
        "candidates": cands,
        "count": 30,
        "noise": {"position_mm": 0.02},
        "time_limit_s": 120,  # a safety cap only: never reached by this case, even under load
    }
    runs = [client.post("/v1/selections", json=b) for b in (body, body, {**body, "seed": 0})]
    assert all(r.status_code == 200 for r in runs), runs[0].text
    out = [r.json() for r in runs]
    assert out[0]["selected"] == out[1]["selected"] == out[2]["selected"]
    assert out[0]["logdet"] == out[1]["logdet"] == out[2]["logdet"]
    assert out[0]["bound"]["logdet_upper"] == out[1]["bound"]["logdet_upper"]
    assert all(o["status"] == "converged" and not o["time_limited"] for o in out)
    assert out[0]["message"] and out[0]["bound"]["method"] in ("conic", "first_order")
