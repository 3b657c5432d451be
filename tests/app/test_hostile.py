"""Hostile clients: content types, malformed bodies, 405 Allow, strict ints, security headers,
CSV parser errors, documented error bodies."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
JSON_POSTS = [
    "/v1/fk",
    "/v1/observability",
    "/v1/candidates",
    "/v1/compensation",
    "/v1/robots",
    "/v1/selections",
    "/v1/calibrations",
]


@pytest.mark.parametrize("path", JSON_POSTS)
def test_json_routes_refuse_simple_request_content_types(client, path) -> None:
    for media in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data"):
        r = client.post(path, content=b'{"robot_id": "seed"}', headers={"content-type": media})
        assert r.status_code == 415, (path, media, r.status_code)
    assert client.get("/v1/robots").status_code == 200  # reads need no content type


@pytest.mark.parametrize("path", JSON_POSTS)
def test_malformed_json_is_a_422_everywhere(client, path) -> None:
    for raw in (b"{bad", b"\xff\xfe", b""):
        r = client.post(path, content=raw, headers={"content-type": "application/json"})
        assert r.status_code == 422, (path, raw, r.status_code, r.text)
        assert r.json()["detail"][0]["loc"][0] == "body"


def test_the_csv_route_takes_multipart_only(client) -> None:
    r = client.post("/v1/calibrations/csv", content=b"q1\n", headers={"content-type": "text/csv"})
    assert r.status_code == 415


def test_405_allow_lists_every_method_of_the_path(client) -> None:
    r = client.delete("/v1/robots")
    assert r.status_code == 405
    assert {m.strip() for m in r.headers["allow"].split(",")} == {"GET", "POST"}
    r = client.put("/v1/selections")
    assert {m.strip() for m in r.headers["allow"].split(",")} == {"GET", "POST"}


def test_booleans_are_not_integers(client) -> None:
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 5, "seed": False})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "seed"]
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": True})
    assert r.status_code == 422


def test_integral_numbers_are_integers(client) -> None:
    # JSON Schema's "integer" includes 5.0: a schema-valid count or seed is accepted.
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 5.0, "seed": 2.0})
    assert r.status_code == 200, r.text
    again = client.post("/v1/candidates", json={"robot_id": "seed", "count": 5, "seed": 2})
    assert r.json()["candidates"] == again.json()["candidates"]
    r = client.post("/v1/candidates", json={"robot_id": "seed", "count": 5.5})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "count"]


def test_security_headers(client) -> None:
    r = client.get("/healthz")
    assert r.headers["x-content-type-options"] == "nosniff"
    for path in ("/docs",):
        html = client.get(path)
        assert "frame-ancestors 'none'" in html.headers["content-security-policy"]
        assert html.headers["x-frame-options"] == "DENY"


def test_report_has_a_csp_allowing_only_its_own_script(client) -> None:
    from .helpers import candidates, jig_measurements

    poses = candidates(client, 30, "position")
    body = {"robot_id": "seed", "measurements": jig_measurements(poses, 0.01, 3)}
    r = client.post("/v1/calibrations", json=body)
    assert r.status_code == 200, r.text
    page = client.get(f"/v1/calibrations/{r.json()['id']}/report")
    policy = page.headers["content-security-policy"]
    directives = {d.split()[0]: d.split()[1:] for d in policy.split("; ")}
    assert directives["script-src"][0].startswith("'sha256-") and len(directives["script-src"]) == 1
    # The page's own script is exactly the one the hash allows.
    import base64
    import hashlib
    import re

    script = re.search(r"<script>(.*?)</script>", page.text, re.S).group(1)
    digest = base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()
    assert directives["script-src"] == [f"'sha256-{digest}'"]
    assert page.headers["x-frame-options"] == "DENY"
    missing = client.get("/v1/calibrations/nope/report")
    assert missing.status_code == 404 and missing.headers["content-type"].startswith(
        "application/json"
    )


def test_the_report_404_is_documented_as_json() -> None:
    doc = json.loads((ROOT / "openapi.json").read_text())
    responses = doc["paths"]["/v1/calibrations/{calibration_id}/report"]["get"]["responses"]
    assert list(responses["404"]["content"]) == ["application/json"]


def _csv_upload(client, text: str):
    return client.post(
        "/v1/calibrations/csv",
        data={"robot_id": "seed"},
        files={"file": ("m.csv", text.encode(), "text/csv")},
    )


HEADER = "q1,q2,q3,q4,q5,q6,measure,value1,value2,value3\n"


def test_csv_cell_over_the_field_limit_is_a_422_naming_line_and_column(client) -> None:
    r = _csv_upload(client, HEADER + "0,0,0,0,0,0,position," + "1" * 140_000 + ",2,3\n")
    assert r.status_code == 422, r.text[:300]
    msg = r.json()["detail"][0]["msg"]
    assert "line 2" in msg and "value1" in msg


def test_csv_quoted_newline_is_a_422_naming_line_and_column(client) -> None:
    r = _csv_upload(client, HEADER + '0,0,0,0,0,0,position,"1\n2",2,3\n')
    assert r.status_code == 422, r.text[:300]
    msg = r.json()["detail"][0]["msg"]
    assert "line 2" in msg and "value1" in msg and "zip" not in msg


def test_the_published_seed_bound_is_the_validated_one(client) -> None:
    doc = json.loads((ROOT / "openapi.json").read_text())
    seed = doc["components"]["schemas"]["CandidatesRequest"]["properties"]["seed"]["anyOf"][0]
    # The document's bounds are doubles: the bound must be exact as one (2**53 - 1 is; the
    # int64 bound 2**63 - 1 was published rounded up to 2**63, admitting refused seeds).
    assert seed["maximum"] == 2**53 - 1 == int(float(2**53 - 1))
    body = {"robot_id": "seed", "count": 3}
    assert client.post("/v1/candidates", json={**body, "seed": 2**53 - 1}).status_code == 200
    r = client.post("/v1/candidates", json={**body, "seed": 2**53})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "seed"]
