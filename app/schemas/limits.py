"""The request flag that lets poses outside the joint limits through (core.limits)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

#: ``allow_outside_limits``: poses outside the robot's joint limits are refused (422 naming the
#: pose and the joint) unless this is true.
AllowOutsideLimits = Annotated[
    bool,
    Field(
        description="Accept poses outside the robot's joint limits (default false: 422 naming"
        " the pose and the joint). For a robot whose limits are not known well.",
        strict=True,
    ),
]
