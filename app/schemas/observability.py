"""``/v1/observability``: how well a pose set observes the model parameters."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from app.responses import finite_or_none
from app.schemas.common import EXAMPLE_Q, Indices, Noise, Parameters, Pose, RobotRef, with_example
from app.schemas.limits import AllowOutsideLimits
from core.identifiability import Dependency as CoreDependency
from core.observability import PoseAssessment


def _example() -> dict[str, Any]:
    return {
        "robot_id": "seed",
        "poses": [
            {"id": f"p{i}", "q": list(q), "measure": "pose"} for i, q in enumerate(EXAMPLE_Q)
        ],
        "noise": {"position_mm": 0.02, "orientation_deg": 0.01},
    }


class ObservabilityRequest(RobotRef):
    """Poses (with what is measured at each) to evaluate."""

    model_config = with_example(_example)

    poses: list[Pose] = Field(min_length=1, description="The measurement poses (degrees).")
    parameters: Parameters
    noise: Noise | None = Field(
        None, description="Measurement noise; whitens E and enables 'predicted_rms_mm'."
    )
    allow_outside_limits: AllowOutsideLimits = False


class Dependency(BaseModel):
    """An unidentifiable parameter: its column is a combination of identified ones."""

    name: str = Field(description="The dependent parameter.")
    combination: list[str] = Field(description="Identified parameters it combines (may be empty).")
    coefficients: list[float] = Field(
        description="Coefficients, column units (mm/rad where a rad parameter is explained by"
        " mm ones)."
    )

    @classmethod
    def from_core(cls, dep: CoreDependency) -> Dependency:
        """The API shape of core's :class:`core.identifiability.Dependency`."""
        return cls(
            name=dep.name,
            combination=list(dep.combination),
            coefficients=[float(c) for c in dep.coefficients],
        )


class ObservabilityResponse(BaseModel):
    """Indices, identifiable set and (with noise) predicted accuracy of the pose set."""

    indices: Indices = Field(description="O1–O5 and logdet of the identified columns of E.")
    parameters: list[str] = Field(description="Identified parameter names, in column order.")
    unidentifiable: list[str] = Field(description="Parameters these poses cannot identify.")
    dependencies: list[Dependency] = Field(description="How each unidentifiable one depends.")
    rank: int = Field(description="Numerical rank of E (pivoted QR, relative tolerance 1e-8).")
    n_poses: int = Field(description="M, the number of poses (O1 divides by √M).")
    n_rows: int = Field(description="Rows of E (6 per 'pose', 3 per 'position', 1 per x/y/z).")
    singular_values: list[float] = Field(description="σ of the identified columns, descending.")
    predicted_rms_mm: float | None = Field(
        None,
        description="Cramér–Rao RMS TCP position error after calibrating from these poses, over"
        " the same poses, mm (only when 'noise' is given).",
    )

    @classmethod
    def from_result(cls, result: PoseAssessment) -> ObservabilityResponse:
        """The response of a core :class:`core.observability.PoseAssessment`."""
        ident = result.identifiability
        return cls(
            indices=Indices.from_core(result.indices),
            parameters=list(result.parameters),
            unidentifiable=list(result.unidentifiable),
            dependencies=[Dependency.from_core(d) for d in ident.dependent],
            rank=int(ident.rank),
            n_poses=int(result.n_poses),
            n_rows=int(result.n_rows),
            singular_values=[float(s) for s in result.indices.singular_values],
            predicted_rms_mm=finite_or_none(result.predicted_rms_mm),
        )
