"""Joint-limit and unit checks of request poses (core.limits) with the request's field path."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.errors import InputError
from core.limits import OutsideLimitsError, check_within_limits, radian_warnings
from core.robot import RobotModel


def checked_poses(
    model: RobotModel,
    q_deg: np.ndarray,
    ids: Sequence[str],
    where: str,
    allow_outside_limits: bool,
    nested: bool = True,
    lines: Sequence[int] | None = None,
) -> list[str]:
    """422 naming the pose and joint when a pose is outside the joint limits (unless allowed);
    the warnings to pass on (readings or robot that look like radians).

    ``where`` is the request field of the poses; ``nested``: each item has a ``q`` list
    (``poses[i].q[j]``), else the field is a list of readings (``q[i][j]``). ``lines``: the
    file line of each pose, named in the message.
    """
    if not allow_outside_limits:
        try:
            at_line = None if lines is None else [f"line {n}" for n in lines]
            check_within_limits(model, q_deg, ids, where, at_line)
        except OutsideLimitsError as exc:
            item = (exc.pose, "q", exc.joint) if nested else (exc.pose, exc.joint)
            raise InputError(("body", where, *item), exc.message) from None
    return radian_warnings(model, q_deg)
