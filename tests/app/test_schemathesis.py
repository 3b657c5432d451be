"""A bounded schemathesis run against the committed openapi.json (in the test suite, not bench):
every operation, a few generated cases each, served by the ASGI app in-process.

Checks: no 5xx on any generated input, and responses that conform to the documented schema
when the status is documented.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import response_schema_conformance

from app.main import create_app
from app.settings import Settings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

ROOT = Path(__file__).resolve().parents[2]
#: Generated cases per operation; raise it for a longer run (OBSERVA_SCHEMATHESIS_EXAMPLES=200).
EXAMPLES = int(os.environ.get("OBSERVA_SCHEMATHESIS_EXAMPLES", "5"))
schema = schemathesis.openapi.from_path(ROOT / "openapi.json")


@pytest.fixture(scope="module")
def started_app(tmp_path_factory):
    path = tmp_path_factory.mktemp("schemathesis") / "observa.db"
    app = create_app(
        Settings(database_url=f"sqlite:///{path}", engine_processes=False, max_time_limit_s=0.2)
    )
    with TestClient(app):  # runs the lifespan: store open, examples stored
        yield app


@schema.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_never_fails_on_generated_input(case, started_app) -> None:
    response = case.call(app=started_app)
    assert response.status_code < 500, (case.method, case.path, response.text[:500])
    if str(response.status_code) in case.operation.definition.raw.get("responses", {}):
        response_schema_conformance(None, response, case)
