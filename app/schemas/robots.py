"""``/v1/robots``: store a robot model, list them, read one back."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import ConfigDict, Field, model_validator

from app.schemas.common import Identifier, Joint, Robot, UrdfJoint, seed_robot, with_example
from core.vocabulary import Convention


def _example() -> dict[str, Any]:
    return {"id": "my-cell-robot", **seed_robot(), "name": "cell 3 robot"}


class RobotCreate(Robot):
    """A robot to store; ``id`` is chosen by the service unless given. Either a model
    (``convention`` and ``joints``) or a URDF to import: ``{"name", "urdf", "base_link"?,
    "tip_link"?, "tool"?}`` (the serial chain base_link → tip_link; defaults: the root and the
    one leaf; fixed joints fold into the next movable joint, those after the last into the
    tool)."""

    model_config = with_example(_example)

    convention: Convention | None = Field(  # type: ignore[assignment]
        None, description="Link convention (omit when importing a URDF)."
    )
    joints: list[Joint | UrdfJoint] | None = Field(  # type: ignore[assignment]
        None, min_length=1, max_length=32, description="Joints (omit when importing a URDF)."
    )
    id: Identifier | None = Field(
        None, description="Id to store it under (letters, digits, '_.:-'); default: generated."
    )

    @model_validator(mode="after")
    def _model_or_urdf(self) -> RobotCreate:
        if self.joints is None and self.urdf is None:
            raise ValueError("give a model ('convention' and 'joints') or a URDF ('urdf')")
        if self.joints is not None and self.convention is None:
            raise ValueError("'joints' need a 'convention'")
        return self


class StoredRobot(Robot):
    """A stored robot: the model (mm, degrees) with its id."""

    model_config = ConfigDict(extra="forbid")

    id: str = Field(description="The robot's id, for 'robot_id' in other requests.")
    source: Literal["example", "user", "calibration"] = Field(
        description="'example' (built in), 'user' (POSTed) or 'calibration' (a calibrated model)."
    )
    created_at: str = Field(description="When it was stored (ISO 8601, UTC).")
    joint_names: dict[str, str] | None = Field(
        None,
        exclude_if=lambda value: value is None,
        description="'urdf' robots: j{i} (parameter prefix) → the URDF joint's name.",
    )
