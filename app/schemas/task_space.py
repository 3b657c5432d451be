"""Shapes of the task-space (criterion ``I``) parts of ``/v1/selections`` (issue 13)."""

from __future__ import annotations

from pydantic import BaseModel, Field, model_validator

from app.schemas.common import SEED_MAX, Number, Strict

#: Most work poses a request may give or ask for (W is a mean: more only cost time).
MAX_WORK_POSES = 100_000


class WorkBox(Strict):
    """An axis-aligned TCP box in the base frame (mm)."""

    min: list[Number] = Field(min_length=3, max_length=3, description="Lower corner x, y, z, mm.")
    max: list[Number] = Field(min_length=3, max_length=3, description="Upper corner x, y, z, mm.")


class Work(Strict):
    """Where the robot works: its joint values, or a TCP box filled with ``count`` poses
    drawn within the joint limits (quasi-random, seeded)."""

    q: list[list[Number]] | None = Field(
        None,
        min_length=1,
        max_length=MAX_WORK_POSES,
        description="Work poses' joint values, degrees, one list per pose (within the limits).",
    )
    box: WorkBox | None = Field(None, description="A TCP box instead of joint values.")
    count: int | None = Field(
        None, ge=1, le=MAX_WORK_POSES, description="Poses drawn in the box (default 200)."
    )
    seed: int | None = Field(None, ge=0, le=SEED_MAX, description="Seed of the box's draws.")
    orientation_mm_per_deg: float | None = Field(
        None,
        gt=0,
        le=1e6,
        allow_inf_nan=False,
        description="Weigh the orientation error in: 1° counts as this many mm (default: the"
        " position error only).",
    )

    @model_validator(mode="after")
    def _one_form(self) -> Work:
        if (self.q is None) == (self.box is None):
            raise ValueError("give exactly one of 'q' (work joint values) or 'box'")
        if self.count is not None and self.box is None:
            raise ValueError("'count' goes with 'box' (the poses drawn in it)")
        return self


class AccuracyMapOut(BaseModel):
    """Predicted TCP standard deviation at each work pose, before and after the selection."""

    tcp_mm: list[list[float]] = Field(description="Work poses' nominal TCP x, y, z, mm.")
    std_before_mm: list[float | None] = Field(
        description="With the measured poses only, mm (null: they do not identify the model)."
    )
    std_after_mm: list[float | None] = Field(description="With the measured + selected poses, mm.")


class RefinementOut(BaseModel):
    """The selected poses moved locally (within the limits and ``step_deg``) to lower tr(W C)."""

    q: list[list[float]] = Field(description="Refined joint values, degrees, in 'selected' order.")
    rms_before_mm: float = Field(description="Predicted work-pose RMS before refining, mm.")
    rms_after_mm: float = Field(description="After refining, mm.")
    gain: float = Field(description="1 − after/before (relative reduction of the RMS).")
    status: str = Field(description="The optimizer's status.")
