"""``/v1/candidates``: random candidate poses within the joint limits (and a TCP box)."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, Field, model_validator

from app.schemas.cell import CellFields
from app.schemas.common import SEED_MAX, Integral, Number, Pose, RobotRef, Strict, with_example
from core.candidates import CandidateSet, FeasibleCandidates
from core.feasibility import REASONS


def _example() -> dict[str, Any]:
    return {
        "robot_id": "seed",
        "count": 200,
        "measure": "xyz",
        "seed": 1,
        "box": {"min": [-800.0, -800.0, -200.0], "max": [800.0, 800.0, 1200.0]},
    }


class Box(Strict):
    """An axis-aligned box for the TCP position, base frame, mm."""

    min: list[Number] = Field(min_length=3, max_length=3, description="Lower corner x, y, z, mm.")
    max: list[Number] = Field(min_length=3, max_length=3, description="Upper corner x, y, z, mm.")

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        for axis, lo, hi in zip("xyz", self.min, self.max, strict=True):
            if lo > hi:
                raise ValueError(f"box: min {axis} ({lo} mm) is greater than max {axis} ({hi} mm)")
        return self


class CandidatesRequest(RobotRef, CellFields):
    """How many candidate poses to draw, and what each will measure; with ``instrument``,
    ``obstacles`` or ``link_radii_mm``, only poses the cell can measure are returned."""

    model_config = with_example(_example)

    count: Annotated[int, Integral] = Field(
        ge=1, strict=True, description="Number of candidate poses wanted."
    )
    measure: str | None = Field(
        None,
        pattern=r"^(pose|position|x|y|z|[xyz]{2,12})$",
        description="Measurement kind of every candidate ('pose', 'position', 'x', 'y', 'z'), or"
        " single coordinates cycled over the candidates, e.g. 'xyz' (x, y, z, x, ...: the jig).",
    )
    seed: Annotated[int | None, Integral] = Field(
        None,
        strict=True,
        ge=0,
        le=SEED_MAX,
        description="Random seed (same seed, same candidates).",
    )
    box: Box | None = Field(None, description="Keep only poses whose TCP is inside this box (mm).")


class CandidatesResponse(BaseModel):
    """Candidate poses (ids 'c0', 'c1', ...) uniform within the joint limits."""

    candidates: list[Pose] = Field(description="The candidate poses (degrees).")
    requested: int = Field(description="Poses asked for.")
    generated: int = Field(description="Poses returned (fewer when the box rejects too many).")
    warnings: list[str] = Field(description="Anything the client should know.")
    draws: int | None = Field(None, description="Joint readings drawn (with a cell).")
    rejected: dict[str, int] | None = Field(
        None,
        description="Draws rejected by first failing reason: joint_limits, range, facing, "
        "line_of_sight, self_collision, obstacle (with a cell).",
    )

    @classmethod
    def from_result(cls, result: CandidateSet | FeasibleCandidates) -> CandidatesResponse:
        """The response of a core :class:`core.candidates.CandidateSet`, or of
        :class:`core.candidates.FeasibleCandidates` with draws and rejections (ids 'c0', …)."""
        kinds = [str(k) for k in result.kinds]
        feasible = isinstance(result, FeasibleCandidates)
        return cls(
            candidates=[
                Pose(id=f"c{i}", q=q, measure=k)  # type: ignore[arg-type]
                for i, (q, k) in enumerate(zip(result.q_deg.tolist(), kinds, strict=True))
            ],
            requested=int(result.requested),
            generated=int(result.q_deg.shape[0]),
            warnings=list(result.warnings),
            draws=int(result.draws) if feasible else None,
            rejected={r: int(result.rejected.get(r, 0)) for r in REASONS} if feasible else None,
        )
