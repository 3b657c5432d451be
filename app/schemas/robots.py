"""``/v1/robots``: store a robot model, list them, read one back."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import ConfigDict, Field

from app.schemas.common import Identifier, Robot, seed_robot, with_example


def _example() -> dict[str, Any]:
    return {"id": "my-cell-robot", **seed_robot(), "name": "cell 3 robot"}


class RobotCreate(Robot):
    """A robot to store; ``id`` is chosen by the service unless given."""

    model_config = with_example(_example)

    id: Identifier | None = Field(
        None, description="Id to store it under (letters, digits, '_.:-'); default: generated."
    )


class StoredRobot(Robot):
    """A stored robot: the model (mm, degrees) with its id."""

    model_config = ConfigDict(extra="forbid")

    id: str = Field(description="The robot's id, for 'robot_id' in other requests.")
    source: Literal["example", "user", "calibration"] = Field(
        description="'example' (built in), 'user' (POSTed) or 'calibration' (a calibrated model)."
    )
    created_at: str = Field(description="When it was stored (ISO 8601, UTC).")
