"""API key (401, constant-time compare), CORS closed by default, 413 over the body limit."""

from __future__ import annotations

import json

from core.robot import load_example

FK = {"robot_id": "seed", "q": [[0.0] * 6]}


def test_no_key_configured_means_open(client) -> None:
    assert client.post("/v1/fk", json=FK).status_code == 200


def test_api_key_required_on_every_v1_route(make_client) -> None:
    client = make_client(api_key="s3cret-key")
    assert client.post("/v1/fk", json=FK).status_code == 401
    assert client.get("/v1/robots").status_code == 401
    assert client.get("/v1/robots/seed").status_code == 401
    assert client.get("/v1/selections/x").status_code == 401
    r = client.post("/v1/fk", json=FK, headers={"X-API-Key": "wrong"})
    assert r.status_code == 401 and "API key" in r.json()["detail"]
    assert client.post("/v1/fk", json=FK, headers={"X-API-Key": "s3cret-key"}).status_code == 200
    auth = {"Authorization": "Bearer s3cret-key"}
    assert client.get("/v1/robots/seed", headers=auth).status_code == 200
    # Health and metrics stay open for probes and scrapers.
    assert client.get("/healthz").status_code == 200
    assert client.get("/readyz").status_code == 200
    assert client.get("/metrics").status_code == 200


def test_key_comparison_is_constant_time(make_client, monkeypatch) -> None:
    import hmac

    import app.access

    calls = []
    real = hmac.compare_digest

    def spy(a, b):
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(app.access.hmac, "compare_digest", spy)
    client = make_client(api_key="k")
    client.post("/v1/fk", json=FK, headers={"X-API-Key": "nope"})
    assert calls == [(b"nope", b"k")]


def test_cors_closed_by_default(client) -> None:
    r = client.options(
        "/v1/fk",
        headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "POST"},
    )
    assert "access-control-allow-origin" not in r.headers
    r = client.post("/v1/fk", json=FK, headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in r.headers


def test_cors_allows_configured_origins_only(make_client) -> None:
    client = make_client(cors_origins=("https://cell.example",))
    ok = client.options(
        "/v1/fk",
        headers={"Origin": "https://cell.example", "Access-Control-Request-Method": "POST"},
    )
    assert ok.headers.get("access-control-allow-origin") == "https://cell.example"
    other = client.post("/v1/fk", json=FK, headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in other.headers


def test_body_over_the_limit_is_413(make_client) -> None:
    client = make_client(max_body_bytes=2000)
    big = {"robot_id": "seed", "q": [[1.0] * 6] * 200}
    r = client.post("/v1/fk", json=big)
    assert r.status_code == 413 and "2000" in r.json()["detail"]
    assert client.post("/v1/fk", json=FK).status_code == 200
    robot = load_example("seed").to_dict()
    assert client.post("/v1/robots", json=robot).status_code == 200  # under the limit


def test_streamed_body_over_the_limit_is_413(make_client) -> None:
    client = make_client(max_body_bytes=2000)
    payload = json.dumps({"robot_id": "seed", "q": [[1.0] * 6] * 200}).encode()

    def chunks():
        for i in range(0, len(payload), 500):
            yield payload[i : i + 500]

    r = client.post("/v1/fk", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413
    small = json.dumps(FK).encode()
    r = client.post("/v1/fk", content=iter([small]), headers={"content-type": "application/json"})
    assert r.status_code == 200


def test_multipart_upload_over_the_limit_is_413(make_client) -> None:
    client = make_client(max_body_bytes=1000)
    r = client.post(
        "/v1/calibrations/csv",
        data={"robot_id": "seed"},
        files={"file": ("big.csv", "x" * 5000, "text/csv")},
    )
    assert r.status_code == 413
