"""A bounded schemathesis run over the app's OpenAPI document (equal to the committed
openapi.json: test_openapi.py), in the test suite, not bench: every operation, a few generated
cases each, served by the ASGI app in-process.

Checks: every built-in check of schemathesis (no 5xx, documented status codes, content types,
headers and bodies, negative data refused, missing required headers, unsupported methods and
their ``Allow``, authentication not ignored, positive data accepted), on every operation. One
refinement of "positive data accepted" (:func:`positive_data_accepted`): a request can fit the
schema and still be refused with the documented 422 for what a schema cannot say (six joint
values for a six-joint stored robot, a count above the number of candidates); such a 422 is
accepted only when every error it lists is the service's own ``value_error``, never a schema
error (``missing``, ``int_type``, ``greater_than``, ...), which would mean the published schema
and the validation disagree. The app has an API key, so that the authentication check means
something.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance

from app.main import create_app
from app.settings import Settings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

#: Generated cases per operation; raise it for a longer run (OBSERVA_SCHEMATHESIS_EXAMPLES=200).
EXAMPLES = int(os.environ.get("OBSERVA_SCHEMATHESIS_EXAMPLES", "5"))
API_KEY = "schemathesis-key"
_DIR = Path(tempfile.mkdtemp(prefix="observa-schemathesis-"))
APP = create_app(
    Settings(
        database_url=f"sqlite:///{_DIR / 'observa.db'}",
        engine_processes=False,
        max_time_limit_s=0.2,
        api_key=API_KEY,
    )
)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module")
def started_app():
    with TestClient(APP):  # runs the lifespan: store open, examples stored, jobs started
        yield APP


def positive_data_accepted(ctx, response, case) -> bool | None:
    """schemathesis' ``positive_data_acceptance``, except a 422 listing only ``value_error``s
    (see the module doc)."""
    if response.status_code == 422:
        detail = response.json().get("detail")
        if (
            isinstance(detail, list)
            and detail
            and all(e.get("type") == "value_error" for e in detail)
        ):
            return None
    return positive_data_acceptance(ctx, response, case)


@schema.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_on_generated_input(case, started_app) -> None:
    # Generated keys repeat across unrelated bodies; a reused key is refused by design (422),
    # which is history, not schema: idempotency is tested in test_jobs.py.
    if case.headers:
        case.headers.pop("Idempotency-Key", None)
    case.call_and_validate(
        headers={"X-API-Key": API_KEY},
        excluded_checks=[positive_data_acceptance],
        additional_checks=[positive_data_accepted],
    )
