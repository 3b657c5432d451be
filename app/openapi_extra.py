"""What the middleware answers, written into the OpenAPI document (its routes cannot declare
it): 415 and ``Idempotency-Key`` on POSTs with a body, 408 for a late body, 503 when the service
is saturated or stopping, and on heavy routes ``Prefer: respond-async`` with its 202."""

from __future__ import annotations

import copy
from typing import Any

from app.heavy import HEAVY_PATHS
from app.idempotency import MAX_KEY_LENGTH
from app.schemas.jobs import JobAccepted

_PROBLEM = {"$ref": "#/components/schemas/Problem"}
_VALIDATION = {"$ref": "#/components/schemas/HTTPValidationError"}


def _json(schema: dict[str, Any], description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": schema}}}


def _header_param(name: str, description: str, max_length: int | None) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "string"}
    if max_length is not None:
        schema.update(minLength=1, maxLength=max_length)
    return {
        "name": name,
        "in": "header",
        "required": False,
        "description": description,
        "schema": schema,
    }


def document_service_responses(document: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``document`` with the middleware's answers and headers added."""
    out = copy.deepcopy(document)
    schemas = out.setdefault("components", {}).setdefault("schemas", {})
    accepted = JobAccepted.model_json_schema(ref_template="#/components/schemas/{model}")
    schemas["JobAccepted"] = accepted
    for path, item in out.get("paths", {}).items():
        if not path.startswith("/v1/"):
            continue
        for method, op in item.items():
            responses = op.setdefault("responses", {})
            for code, response in responses.items():
                content = response.get("content", {})
                if code >= "400" and "text/html" in content:  # errors are JSON on every route
                    content["application/json"] = content.pop("text/html")
            responses.setdefault(
                "503", _json(_PROBLEM, "Saturated (heavy queue full) or stopping: retry later.")
            )
            if method != "post" or "requestBody" not in op:
                continue
            responses.setdefault("415", _json(_PROBLEM, "Not the route's content type."))
            responses.setdefault("408", _json(_PROBLEM, "The body arrived too slowly."))
            responses.setdefault(
                "409", _json(_PROBLEM, "A request with this Idempotency-Key is in progress.")
            )
            responses.setdefault("422", _json(_VALIDATION, "Validation Error"))
            params = op.setdefault("parameters", [])
            params.append(
                _header_param(
                    "Idempotency-Key",
                    "Retry safely: a repeated request with this key gets the first answer"
                    " again; the key with a different request: 422.",
                    MAX_KEY_LENGTH,
                )
            )
            if path in HEAVY_PATHS:
                params.append(
                    _header_param(
                        "Prefer",
                        "'respond-async' (RFC 7240): answer 202 at once and run as a job"
                        " (GET /v1/jobs/{id}); other preferences are ignored.",
                        None,
                    )
                )
                responses["202"] = {
                    "description": "Accepted as a job (with Prefer: respond-async); Location"
                    " is /v1/jobs/{id}.",
                    "headers": {
                        "Location": {"schema": {"type": "string"}},
                        "Preference-Applied": {"schema": {"type": "string"}},
                    },
                    "content": {
                        "application/json": {"schema": {"$ref": "#/components/schemas/JobAccepted"}}
                    },
                }
    return out
