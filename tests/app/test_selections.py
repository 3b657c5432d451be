"""/v1/selections: the engine's answer through HTTP, stored and read back; errors are 422."""

from __future__ import annotations

import numpy as np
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
