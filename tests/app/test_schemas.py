"""The schemas' closed word sets are core's (core.vocabulary): the OpenAPI enums equal the core
tuples, so a word added in core cannot be missing from the API or the other way round."""

from __future__ import annotations

from typing import get_args

from app.schemas.calibrations import CalibrationRequest
from app.schemas.common import Pose, Robot
from app.schemas.selections import SelectionRequest
from core.measurements import KINDS
from core.robot import CONVENTIONS
from core.vocabulary import CONVENTION_NAMES, CRITERIA, MEASURES, METHODS, ROBUST_LOSSES, STATUSES


def _enum(model, field: str) -> tuple[str, ...]:
    return tuple(get_args(model.model_fields[field].annotation))


def test_schema_enums_are_the_core_tuples() -> None:
    assert _enum(Pose, "measure") == MEASURES == KINDS
    assert _enum(Robot, "convention") == CONVENTION_NAMES == CONVENTIONS
    assert _enum(CalibrationRequest, "robust") == ROBUST_LOSSES
    assert _enum(SelectionRequest, "criterion") == CRITERIA
    assert _enum(SelectionRequest, "method") == METHODS


def test_openapi_enums_are_the_core_tuples(client) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    assert tuple(schemas["Pose"]["properties"]["measure"]["enum"]) == MEASURES
    assert tuple(schemas["CalibrationRequest"]["properties"]["robust"]["enum"]) == ROBUST_LOSSES


def test_calibration_status_words_are_core_statuses_and_converged_follows(client) -> None:
    from .helpers import candidates, jig_measurements

    poses = candidates(client, 30, "xyz", seed=3)
    body = {"robot_id": "seed", "measurements": jig_measurements(poses, 0.01, seed=1)}
    for limit, status in ((1, "iteration_limit"), (200, "converged")):
        r = client.post("/v1/calibrations", json={**body, "max_iterations": limit})
        assert r.status_code == 200, r.text
        out = r.json()
        assert out["status"] == status and out["status"] in STATUSES
        assert out["converged"] is (status == "converged")
