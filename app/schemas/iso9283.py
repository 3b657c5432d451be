"""``/v1/iso9283``: ISO 9283 test poses, and pose accuracy / repeatability from repeated
measurements (core.iso9283, docs/iso9283.md)."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, Field

from app.schemas.candidates import Box
from app.schemas.common import Frame, Integral, Number, RobotRef, Strict, with_example


def _poses_example() -> dict[str, Any]:
    return {"robot_id": "ur10", "seed": 0}


def _results_example() -> dict[str, Any]:
    return {
        "before": [
            {
                "commanded": [0.0, 0.0, 0.0, 179.0, 0.0, -90.0],
                "attained": [
                    [1.0, 0.0, 0.0, -179.0, 0.1, -90.0],
                    [0.0, 2.0, 0.0, 179.5, 0.2, -90.0],
                    [0.0, 0.0, 3.0, 178.0, 0.3, -90.0],
                ],
            }
        ]
    }


class IsoPosesRequest(RobotRef):
    """The robot whose ISO 9283 test cube and poses P1–P5 are wanted."""

    model_config = with_example(_poses_example)

    seed: Annotated[int, Integral] = Field(
        0, strict=True, ge=0, le=2**32 - 1, description="Seed of the working-space samples."
    )
    box: Box | None = Field(
        None, description="Region of use: only samples whose TCP is inside count (mm)."
    )


class IsoPose(BaseModel):
    """One test pose."""

    name: str = Field(description="'P1' … 'P5'.")
    frame: Frame = Field(description="The commanded TCP frame (mm, degrees).")
    q: list[float] = Field(description="Joint readings reaching it, degrees.")
    reachable: bool = Field(description="Reached within the tolerances and joint limits.")


class IsoPosesResponse(BaseModel):
    """The test cube, its diagonal plane and the poses P1–P5."""

    cube_min_mm: list[float] = Field(description="The cube's lowest corner x, y, z, mm.")
    edge_mm: float = Field(description="The cube's edge, mm.")
    plane_corners_mm: list[list[float]] = Field(description="C1, C2, C7, C8 (x, y, z mm).")
    poses: list[IsoPose] = Field(description="P1 (centre) … P5.")
    status: str = Field(description="'converged' (all reached) or 'partial'.")
    message: str = Field(description="What was done, in words.")
    warnings: list[str] = Field(description="Anything the client should know.")


class PoseCycles(Strict):
    """One commanded pose and the n poses attained over the cycles."""

    commanded: list[Number] = Field(
        min_length=3, max_length=6, description="x, y, z mm (and rx, ry, rz degrees)."
    )
    attained: list[list[Number]] = Field(
        min_length=2,
        max_length=1000,
        description="n measured poses, each like 'commanded' (the standard asks n = 30).",
    )


class ResultsRequest(Strict):
    """Repeated measurements of the test poses, before and (optionally) after compensation."""

    model_config = with_example(_results_example)

    before: list[PoseCycles] = Field(
        min_length=1, max_length=100, description="Commanded with the nominal joint readings."
    )
    after: list[PoseCycles] | None = Field(
        None, max_length=100, description="Commanded with the compensated joint readings."
    )


class Characteristics(BaseModel):
    """ISO 9283 AP and RP of one pose (mm, degrees; null orientation without frames)."""

    ap_p: float = Field(description="Position accuracy AP_P, mm.")
    ap_x: float = Field(description="AP_x = x̄ − x_c, mm.")
    ap_y: float = Field(description="AP_y, mm.")
    ap_z: float = Field(description="AP_z, mm.")
    ap_a: float | None = Field(description="AP_a = ā − a_c, degrees.")
    ap_b: float | None = Field(description="AP_b, degrees.")
    ap_c: float | None = Field(description="AP_c, degrees.")
    rp_l: float = Field(description="Position repeatability RP_l = l̄ + 3 S_l, mm.")
    rp_a: float | None = Field(description="RP_a = 3 S_a, degrees.")
    rp_b: float | None = Field(description="RP_b, degrees.")
    rp_c: float | None = Field(description="RP_c, degrees.")
    cycles: int = Field(description="n.")


class ResultsResponse(BaseModel):
    """AP and RP per pose, before and after compensation."""

    before: list[Characteristics] = Field(description="Per pose, request order.")
    after: list[Characteristics] | None = Field(description="Per pose, request order.")
    warnings: list[str] = Field(description="Anything the client should know.")
