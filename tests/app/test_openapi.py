"""openapi.json is the app's own document, and every worked request example is accepted."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from app.main import create_app

ROOT = Path(__file__).resolve().parents[2]

EXAMPLES = {
    "/v1/fk": "FKRequest",
    "/v1/observability": "ObservabilityRequest",
    "/v1/selections": "SelectionRequest",
    "/v1/calibrations": "CalibrationRequest",
    "/v1/candidates": "CandidatesRequest",
    "/v1/compensation": "CompensationRequest",
    "/v1/robots": "RobotCreate",
}


def test_committed_openapi_json_matches_the_app() -> None:
    committed = json.loads((ROOT / "openapi.json").read_text(encoding="utf-8"))
    assert committed == create_app().openapi(), (
        "openapi.json is stale: run python3 scripts/generate_openapi.py"
    )


def test_contract_paths_and_fields_are_documented() -> None:
    doc = create_app().openapi()
    for path in (
        "/v1/fk",
        "/v1/observability",
        "/v1/selections",
        "/v1/calibrations",
        "/v1/compensation",
        "/v1/candidates",
        "/v1/robots",
        "/v1/robots/{robot_id}",
        "/v1/selections/{selection_id}",
        "/v1/calibrations/{calibration_id}",
        "/healthz",
        "/readyz",
        "/metrics",
    ):
        assert path in doc["paths"], path
    schemas = doc["components"]["schemas"]
    fields = {
        "FKResponse": {"frames"},
        "ObservabilityResponse": {
            "indices",
            "parameters",
            "unidentifiable",
            "rank",
            "predicted_rms_mm",
        },
        "SelectionResponse": {
            "id",
            "selected",
            "indices",
            "bound",
            "parameters",
            "unidentifiable",
            "method",
            "elapsed_s",
        },
        "CalibrationResponse": {
            "id",
            "robot",
            "estimates",
            "unidentifiable",
            "rms_before_mm",
            "rms_after_mm",
            "converged",
            "iterations",
        },
        "CompensationResponse": {"q", "residual_mm"},
        "CandidatesResponse": {"candidates"},
        "Indices": {"O1", "O2", "O3", "O4", "O5", "logdet"},
        "Pose": {"id", "q", "measure"},
        "Robot": {"name", "convention", "joints", "base", "tool"},
    }
    for name, wanted in fields.items():
        assert wanted <= set(schemas[name]["properties"]), name


def _descriptions_missing(schemas: dict) -> list[str]:
    missing = []
    for name, schema in schemas.items():
        for field, prop in schema.get("properties", {}).items():
            if not prop.get("description"):
                missing.append(f"{name}.{field}")
    return missing


def test_every_field_is_described() -> None:
    schemas = create_app().openapi()["components"]["schemas"]
    ours = {
        k: v
        for k, v in schemas.items()
        if not k.startswith(("HTTPValidationError", "ValidationError", "Body_"))
    }
    assert _descriptions_missing(ours) == []


@pytest.mark.parametrize("path,schema", sorted(EXAMPLES.items()))
def test_worked_examples_are_accepted(make_client, path: str, schema: str) -> None:
    client = make_client(max_time_limit_s=1.0)
    doc = client.app.openapi()
    example = doc["components"]["schemas"][schema]["examples"][0]
    r = client.post(path, json=example)
    assert r.status_code == 200, r.text


#: A readable operation id: snake_case words, no path or method fragments (FastAPI's default
#: ``create_selection_v1_selections_post`` is what this rules out).
READABLE_ID = re.compile(r"[a-z]+(_[a-z]+)*")
PATH_FRAGMENTS = ("v1", "__", "_get", "_post", "_put", "_delete", "_patch", "_id")


def test_operation_ids_are_unique_and_readable() -> None:
    doc = create_app().openapi()
    ids = [op["operationId"] for item in doc["paths"].values() for op in item.values()]
    assert len(ids) == len(set(ids)), sorted(ids)
    for op_id in ids:
        assert READABLE_ID.fullmatch(op_id), op_id
        assert not any(f in op_id for f in PATH_FRAGMENTS), op_id
    paths = doc["paths"]
    assert paths["/v1/selections"]["post"]["operationId"] == "create_selection"
    assert paths["/v1/calibrations/{calibration_id}"]["get"]["operationId"] == "get_calibration"
    assert paths["/v1/fk"]["post"]["operationId"] == "forward_kinematics"


def test_document_version_is_the_package_version() -> None:
    from app.version import __version__

    assert create_app().openapi()["info"]["version"] == __version__
