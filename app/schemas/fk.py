"""``/v1/fk``: forward kinematics, the TCP frame in the base frame for each joint reading."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from app.schemas.common import EXAMPLE_Q, Frame, Number, RobotRef, with_example
from app.schemas.limits import AllowOutsideLimits


def _example() -> dict[str, Any]:
    return {"robot_id": "seed", "q": [list(q) for q in EXAMPLE_Q[:2]]}


class FKRequest(RobotRef):
    """Joint readings to evaluate the robot at."""

    model_config = with_example(_example)

    q: list[list[Number]] = Field(
        min_length=1,
        description="Joint readings, degrees (mm for prismatic joints): one list of n per pose.",
    )
    allow_outside_limits: AllowOutsideLimits = False


class FKResponse(BaseModel):
    """The TCP frame (x, y, z mm; rx, ry, rz degrees) in the base/measurement frame per pose."""

    frames: list[Frame] = Field(description="One TCP frame per pose, in request order (mm, deg).")
