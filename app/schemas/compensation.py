"""``/v1/compensation``: corrected joint commands so the calibrated robot reaches the targets."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, Field, model_validator

from app.responses import floats
from app.schemas.common import EXAMPLE_Q, Frame, Identifier, Number, Robot, RobotRef, with_example
from core.compensation import CompensationResult


def _example() -> dict[str, Any]:
    from core.robot import load_example

    return {
        "robot": {**load_example("seed", "real").to_dict(), "name": "seed calibrated"},
        "nominal_robot_id": "seed",
        "q": [list(q) for q in EXAMPLE_Q[:3]],
    }


class CompensationRequest(RobotRef):
    """The calibrated robot, and targets as frames or as nominal joint commands."""

    model_config = with_example(_example)

    targets: list[Frame] | None = Field(
        None, description="TCP targets in the base frame (x, y, z mm; rx, ry, rz degrees)."
    )
    match: Literal["pose", "position"] = Field(
        "pose",
        description="'pose': reach position and orientation; 'position': position only (for"
        " 'targets' and for the targets that 'q' defines alike).",
    )
    q: list[list[Number]] | None = Field(
        None,
        description="Nominal joint commands, degrees: without 'targets', the targets are where"
        " the nominal model puts the TCP for them; with 'targets', the solver's start.",
    )
    nominal: Robot | None = Field(
        None,
        description="The nominal model (for 'q'), inline; or 'nominal_robot_id'. Implied when"
        " 'robot_id' is a calibrated robot 'cal-…': the nominal that calibration started from.",
    )
    nominal_robot_id: Identifier | None = Field(None, description="Id of the stored nominal.")
    tolerance_mm: float = Field(
        1e-3, gt=0, le=1e3, allow_inf_nan=False, strict=True, description="Residual accepted, mm."
    )
    max_iterations: int = Field(50, ge=1, le=1000, description="Newton iterations per target.")

    @model_validator(mode="after")
    def _one_target_kind(self) -> CompensationRequest:
        if self.targets is None and self.q is None:
            raise ValueError("give 'targets' (frames) or 'q' (nominal commands), or both")
        if self.targets is not None and self.q is not None and len(self.targets) != len(self.q):
            raise ValueError(
                f"'targets' ({len(self.targets)}) and 'q' ({len(self.q)}) differ in length"
            )
        if self.targets is not None and (
            self.nominal is not None or self.nominal_robot_id is not None
        ):
            raise ValueError(
                "'nominal' / 'nominal_robot_id' only turn 'q' into targets; with 'targets' given"
                " they would have no effect: drop them, or drop 'targets'"
            )
        if self.nominal is not None and self.nominal_robot_id is not None:
            raise ValueError("give at most one of 'nominal' and 'nominal_robot_id'")
        calibrated = self.robot_id is not None and self.robot_id.startswith("cal-")
        if (
            self.targets is None
            and self.nominal is None
            and self.nominal_robot_id is None
            and not calibrated
        ):
            raise ValueError(
                "'q' needs the nominal model: 'nominal' or 'nominal_robot_id' (implied only when"
                " 'robot_id' is a calibrated robot 'cal-…' stored by /v1/calibrations)"
            )
        return self


class CompensationResponse(BaseModel):
    """Corrected commands and how close the calibrated robot gets with them."""

    q: list[list[float]] = Field(description="Corrected joint commands, degrees, per target.")
    residual_mm: list[float | None] = Field(
        description="Remaining TCP position error per target, mm."
    )
    orientation_residual_deg: list[float | None] = Field(
        description="Remaining orientation error per target, degrees (null for position targets)."
    )
    correction_deg: list[list[float | None]] = Field(
        description="q − nominal command, degrees, the smallest signed angle in [−180, 180)"
        " (null without commands)."
    )
    reachable: list[bool] = Field(description="The tolerances are met.")
    within_limits: list[bool] = Field(description="Corrected command within the joint limits.")
    iterations: int = Field(description="Iterations used (the slowest target).")
    status: str = Field(
        description="'converged' (every target reached within limits) or 'partial'."
    )
    message: str = Field(description="What happened, in words.")
    elapsed_s: float = Field(description="Engine time, seconds.")
    warnings: list[str] = Field(description="Anything the client should know.")

    @classmethod
    def from_result(cls, result: CompensationResult) -> CompensationResponse:
        """The response of a core :class:`core.compensation.CompensationResult`."""
        return cls(
            q=floats(result.q_deg),
            residual_mm=floats(result.residual_mm),
            orientation_residual_deg=floats(result.orientation_residual_deg),
            correction_deg=floats(result.correction_deg),
            reachable=[bool(v) for v in np.asarray(result.reachable)],
            within_limits=[bool(v) for v in np.asarray(result.within_limits)],
            iterations=int(result.iterations),
            status=result.status,
            message=result.message,
            elapsed_s=float(result.elapsed_s),
            warnings=list(result.warnings),
        )
