"""/healthz, /readyz, /metrics."""

from __future__ import annotations

from fastapi.testclient import TestClient


def test_healthz_and_readyz(client: TestClient) -> None:
    assert client.get("/healthz").json()["status"] == "ok"
    r = client.get("/readyz")
    assert r.status_code == 200 and r.json()["status"] == "ok"


def test_readyz_503_when_store_does_not_answer(client: TestClient, monkeypatch) -> None:
    store = client.app.state.store

    def broken() -> bool:
        raise OSError("database is gone")

    monkeypatch.setattr(store, "ping", broken)
    r = client.get("/readyz")
    assert r.status_code == 503
    assert r.json()["status"] == "unavailable"
    assert client.get("/healthz").status_code == 200


def test_metrics_count_requests_and_time_the_engine(client: TestClient) -> None:
    client.post("/v1/fk", json={"robot_id": "seed", "q": [[0, 0, 0, 0, 0, 0]]})
    client.post("/v1/fk", json={"robot_id": "seed", "q": [[0, 0]]})
    text = client.get("/metrics").text
    assert 'observa_http_requests_total{method="POST",route="/v1/fk",status="200"} 1.0' in text
    assert 'observa_http_requests_total{method="POST",route="/v1/fk",status="422"} 1.0' in text
    assert 'observa_http_request_duration_seconds_count{method="POST",route="/v1/fk"} 2.0' in text
    assert 'observa_engine_duration_seconds_count{operation="fk"} 1.0' in text


def test_metrics_use_route_templates_not_ids(client: TestClient) -> None:
    client.get("/v1/robots/no-such-robot")
    text = client.get("/metrics").text
    assert 'route="/v1/robots/{robot_id}",status="404"' in text
    assert "no-such-robot" not in text
