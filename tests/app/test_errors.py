"""Bad input never yields a 500: a listed set of >200 malformed requests, each answered 4xx with
a message, and hypothesis-fuzzed bodies on every POST endpoint answered below 500."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.robot import load_example

SEED = load_example("seed").to_dict()
Q0 = [0.0, 10.0, 20.0, 0.0, 30.0, 0.0]
Q1 = [45.0, -20.0, 35.0, 60.0, -40.0, 90.0]

VALID: dict[str, dict[str, Any]] = {
    "/v1/fk": {"robot_id": "seed", "q": [Q0]},
    "/v1/observability": {
        "robot": SEED,
        "poses": [{"q": Q0, "measure": "pose"}, {"q": Q1, "measure": "pose"}],
        "parameters": ["j2.a"],
        "noise": {"position_mm": 0.1, "orientation_deg": 0.1},
    },
    "/v1/selections": {
        "robot_id": "seed",
        "candidates": [{"id": "a", "q": Q0, "measure": "pose"}, {"id": "b", "q": Q1}],
        "count": 1,
        "criterion": "D",
        "method": "greedy",
        "required": ["a"],
        "parameters": ["j2.a"],
        "time_limit_s": 5,
        "seed": 1,
    },
    "/v1/calibrations": {
        "robot_id": "seed",
        "measurements": [{"q": Q0, "measure": "x", "value": 500.0}],
        "parameters": ["tool.x"],
        "robust": "none",
        "noise": {"position_mm": 0.1},
        "max_iterations": 10,
    },
    "/v1/candidates": {
        "robot_id": "seed",
        "count": 3,
        "measure": "xyz",
        "seed": 1,
        "box": {"min": [-2000, -2000, -2000], "max": [2000, 2000, 2000]},
    },
    "/v1/robots": SEED,
    "/v1/compensation": {"robot_id": "seed", "nominal_robot_id": "seed", "q": [Q0]},
}

#: Values of the wrong type for any field (an object where the field is not one, etc.).
WRONG = [{"bad": 1}, [1, "x"], -1, "text", True]
#: Fields where a given wrong value happens to be valid.
VALID_ANYWAY = {
    ("name", '"text"'),
    ("count", "true"),
    ("max_iterations", "true"),
    ("seed", "true"),
}


def _malformed() -> list[tuple[str, bytes]]:
    cases: list[tuple[str, bytes]] = []
    for path, body in VALID.items():
        for raw in (b"", b"{", b"null", b"[]", b"42", b'"x"', b"{'robot_id': 'seed'}"):
            cases.append((path, raw))
        cases.append((path, json.dumps({**body, "unexpected": 1}).encode()))
        for key in body:
            for value in WRONG:
                if (key, json.dumps(value)) in VALID_ANYWAY:
                    continue
                cases.append((path, json.dumps({**body, key: value}).encode()))
        for token in (b"NaN", b"Infinity", b"1e999"):
            text = json.dumps(body).replace("0.0", "@", 1).encode().replace(b"@", token, 1)
            if text != json.dumps(body).encode():
                cases.append((path, text))
    robot_bad = [
        {**SEED, "convention": "xx"},
        {**SEED, "joints": []},
        {**SEED, "joints": [{"theta": "a"}]},
        {**SEED, "joints": [{"theta": 0, "extra": 1}]},
        {**SEED, "joints": [{"theta": 0, "min": 5, "max": -5}]},
        {**SEED, "base": {"x": "1mm"}},
        {**SEED, "tool": [1, 2, 3]},
        {**SEED, "joints": [{"d": 1e12}]},
        {**{k: v for k, v in SEED.items() if k != "convention"}},
        {**SEED, "convention": "mdh", "joints": [{"beta": 2.0}]},
    ]
    for robot in robot_bad:
        cases.append(("/v1/robots", json.dumps(robot).encode()))
        cases.append(("/v1/fk", json.dumps({"robot": robot, "q": [Q0]}).encode()))
    q_bad = [[], [[]], [Q0[:5]], [Q0 + [0.0]], [["a"] * 6], [Q0, 3], "q", [[None] * 6]]
    for q in q_bad:
        cases.append(("/v1/fk", json.dumps({"robot_id": "seed", "q": q}).encode()))
    sel = VALID["/v1/selections"]
    for change in (
        {"count": 0},
        {"count": 3},
        {"required": ["zz"]},
        {"required": ["a", "a"]},
        {"criterion": "Z"},
        {"method": "magic"},
        {"time_limit_s": 0},
        {"time_limit_s": -3},
        {"parameters": ["j99.a"]},
        {"parameters": ["tool.rz", "tool.rz"]},
        {"candidates": []},
        {"candidates": [{"q": Q0, "measure": "w"}]},
        {"candidates": [{"id": "", "q": Q0}]},
        {"candidates": [{"id": "a", "q": Q0}] * 2},
        {"robot_id": "no-such-robot"},
        {"robot": SEED},
        {"noise": {"position_mm": 0}},
        {"noise": {"position_mm": -1}},
        {"seed": -1},
    ):
        cases.append(("/v1/selections", json.dumps({**sel, **change}).encode()))
    cal = VALID["/v1/calibrations"]
    for m in (
        {"q": Q0, "measure": "position", "value": 1.0},
        {"q": Q0, "measure": "pose", "value": [1, 2, 3]},
        {"q": Q0, "measure": "x", "value": [1, 2]},
        {"q": Q0, "measure": "x"},
        {"q": Q0[:2], "measure": "x", "value": 1},
        {"q": Q0, "measure": "q", "value": 1},
        {"q": Q0, "value": "1"},
    ):
        cases.append(("/v1/calibrations", json.dumps({**cal, "measurements": [m]}).encode()))
    comp = VALID["/v1/compensation"]
    for change in (
        {"targets": [{"x": 1}, {"y": 2}]},
        {"q": None},
        {"nominal_robot_id": None},
        {"nominal": SEED},
        {"q": [Q0[:3]]},
        {"tolerance_mm": 0},
        {"match": "orientation"},
    ):
        cases.append(("/v1/compensation", json.dumps({**comp, **change}).encode()))
    return cases


CASES = _malformed()


def test_there_are_at_least_200_cases() -> None:
    assert len(CASES) >= 200


@pytest.fixture(scope="module")
def shared_client(tmp_path_factory) -> TestClient:
    from app.main import create_app
    from app.settings import Settings

    path = tmp_path_factory.mktemp("errors") / "observa.db"
    with TestClient(
        create_app(Settings(database_url=f"sqlite:///{path}", engine_processes=False))
    ) as client:
        yield client


@pytest.mark.parametrize("path,raw", CASES, ids=[f"{i}:{p}" for i, (p, _) in enumerate(CASES)])
def test_malformed_request_is_4xx_with_a_message(shared_client: TestClient, path, raw) -> None:
    r = shared_client.post(path, content=raw, headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500, (r.status_code, raw[:300], r.text[:500])
    detail = r.json()["detail"]
    if isinstance(detail, list):
        assert detail and all(d["msg"] for d in detail)
    else:
        assert isinstance(detail, str) and detail


def test_bad_paths_and_queries_are_4xx(shared_client: TestClient) -> None:
    for url in (
        "/v1/robots/" + "x" * 65,
        "/v1/selections/" + "y" * 100,
        "/v1/calibrations/%00",
        "/v1/robots?limit=0",
        "/v1/robots?limit=abc",
        "/v1/selections?offset=-1",
        "/v1/nothing",
    ):
        r = shared_client.get(url)
        assert 400 <= r.status_code < 500, (url, r.status_code, r.text)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**12), 10**12) | st.floats() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=10), inner, max_size=6)
    ),
    max_leaves=30,
)


def _mutated(path: str):
    base = VALID[path]
    keys = st.sampled_from(sorted(base) + ["robot", "q", "poses", "candidates", "count"])
    return st.one_of(
        json_values,
        st.dictionaries(keys, json_values, max_size=6).map(lambda d: {**base, **d}),
    )


@pytest.mark.parametrize("path", sorted(VALID))
def test_fuzzed_bodies_never_500(shared_client: TestClient, path: str) -> None:
    @settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
    @given(body=_mutated(path))
    def run(body: Any) -> None:
        raw = json.dumps(body, allow_nan=True).encode()
        r = shared_client.post(path, content=raw, headers={"content-type": "application/json"})
        assert r.status_code < 500, (body, r.text[:500])

    run()


# ------------------------------------------------------------------ defects: 500 with a request id


def _defect_client(db_url: str) -> TestClient:
    from app.main import create_app
    from app.settings import Settings

    settings = Settings(database_url=db_url, engine_processes=False)
    return TestClient(create_app(settings), raise_server_exceptions=False)


@pytest.mark.parametrize(
    "exc", [RuntimeError("boom at /srv/x.py"), ZeroDivisionError("division by zero"), KeyError("k")]
)
def test_a_defect_in_an_engine_call_is_500_with_a_request_id(
    db_url: str, monkeypatch, caplog, exc: Exception
) -> None:
    def broken(model, q):
        raise exc

    monkeypatch.setattr("app.routers.fk.tcp_frames", broken)
    with _defect_client(db_url) as client, caplog.at_level("ERROR", logger="observa"):
        r = client.post("/v1/fk", json={"robot_id": "seed", "q": [Q0]})
    assert r.status_code == 500
    body = r.json()
    assert set(body) == {"detail", "request_id"}
    assert body["request_id"] == r.headers["x-request-id"] and len(body["request_id"]) >= 16
    assert "Traceback" not in r.text and ".py" not in r.text and type(exc).__name__ not in r.text
    logged = "\n".join(rec.getMessage() for rec in caplog.records)
    assert body["request_id"] in logged and "Traceback" in logged and "broken" in logged


def test_a_value_error_from_the_engine_is_a_defect_not_a_422(db_url: str, monkeypatch) -> None:
    """A plain ValueError (or numpy's LinAlgError) is a bug of ours, never blamed on the client."""

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr("app.analysis.assess_poses", broken)
    body = VALID["/v1/observability"]
    with _defect_client(db_url) as client:
        r = client.post("/v1/observability", json=body)
    assert r.status_code == 500 and "request_id" in r.json()


def test_input_errors_stay_422_with_the_field_and_carry_the_request_id(shared_client) -> None:
    r = shared_client.post(
        "/v1/candidates",
        json={"robot_id": "seed", "count": 3, "box": {"min": [0, 0, 0], "max": [1, -1, 1]}},
    )
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"][0] == "body" and "box" in r.text
    assert r.headers["x-request-id"]


def test_a_well_formed_request_id_is_honoured_and_a_bad_one_replaced(shared_client) -> None:
    r = shared_client.get("/healthz", headers={"X-Request-ID": "abc-123.run:7"})
    assert r.headers["x-request-id"] == "abc-123.run:7"
    for bad in ("", "a b", "x" * 200, "<script>"):
        r = shared_client.get("/healthz", headers={"X-Request-ID": bad})
        assert r.headers["x-request-id"] != bad and len(r.headers["x-request-id"]) == 32


def test_the_app_errors_pickle() -> None:
    """They cross the engine worker boundary (spawned processes) intact."""
    import pickle

    from app.errors import EngineDefect, EngineUnavailableError, InputError
    from core.errors import InputError as CoreInputError

    err = InputError(("body", "candidates", 4, "q"), "expected 6 joint values")
    back = pickle.loads(pickle.dumps(err))
    assert isinstance(back, CoreInputError)
    assert (back.loc, back.msg, back.field) == (err.loc, err.msg, "candidates[4].q")
    defect = pickle.loads(pickle.dumps(EngineDefect("KeyError", "'k'", "Traceback ...")))
    assert (defect.kind, defect.message, defect.trace) == ("KeyError", "'k'", "Traceback ...")
    assert str(pickle.loads(pickle.dumps(EngineUnavailableError("retry")))) == "retry"
