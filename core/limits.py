"""Sanity of joint readings against a robot: poses outside the joint limits, and angles that
look like radians where degrees are expected (the interfaces are in degrees, CONVENTIONS.md).

A pose outside the limits cannot be reached, so measuring or selecting it is a mistake unless
the caller says otherwise (``allow_outside_limits``). Radians given as degrees do not fail any
check on their own: every reading lies within ±π "degrees", so the robot barely moves, and a
robot whose limits are ±2.97 "degrees" refuses every real pose. Both patterns are recognised and
named in a warning.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from core.errors import ModelError
from core.robot import RobotModel

#: Readings within ±(π + this) degrees everywhere look like radians.
RADIAN_MARGIN = 0.01
#: A reading set this small can sit within ±π° on purpose (a few poses near home).
MIN_POSES_FOR_RADIAN_CHECK = 5


def limit_violations(model: RobotModel, q_deg: np.ndarray) -> np.ndarray:
    """Mask (N, n) of readings outside ``model``'s joint limits (degrees, limits inclusive)."""
    q = model.check_q(q_deg)
    limits = model.joint_limits_deg()
    return (q < limits[:, 0]) | (q > limits[:, 1])


class OutsideLimitsError(ModelError):
    """A pose outside the joint limits; ``pose`` and ``joint`` (0-based) say which."""

    pose: int | None = None
    joint: int | None = None


def check_within_limits(
    model: RobotModel,
    q_deg: np.ndarray,
    ids: Sequence[str],
    field: str = "poses",
    where: Sequence[str] | None = None,
) -> None:
    """Raise :class:`OutsideLimitsError` naming the first pose (by id, and ``where[i]`` when
    given, e.g. a file line) and joint outside the limits, and how many poses are, with
    ``field`` set to ``"<field>[i].q[j]"``."""
    outside = limit_violations(model, q_deg)
    if not outside.any():
        return
    q = np.asarray(q_deg, dtype=float).reshape(outside.shape)
    limits = model.joint_limits_deg()
    pose, joint = (int(v) for v in np.argwhere(outside)[0])
    n_poses = int(outside.any(axis=1).sum())
    lo, hi = limits[joint]
    unit = " mm" if model.prismatic()[joint] else "°"
    hint = ""
    if robot_looks_like_radians(model):
        hint = " (the robot's limits look like radians; the interface takes degrees)"
    label = f"{ids[pose]!r}" + ("" if where is None else f" ({where[pose]})")
    err = OutsideLimitsError(
        f"pose {label}: q{joint + 1} = {q[pose, joint]:g}{unit} is outside joint {joint + 1}'s"
        f" limits [{lo:g}, {hi:g}]{unit}{hint}; {n_poses} pose(s) in all are outside. Set"
        " 'allow_outside_limits': true to use them anyway",
        field=f"{field}[{pose}].q[{joint}]",
    )
    err.pose, err.joint = pose, joint
    raise err


def robot_looks_like_radians(model: RobotModel) -> bool:
    """Every revolute joint has both limits given and within ±π (e.g. ±2.97): radians, not
    degrees (prismatic joints, in mm, are not looked at)."""
    revolute = [j for j in model.joints if not j.prismatic]
    if not revolute:
        return False
    bounds = [b for j in revolute for b in (j.min, j.max)]
    if any(b is None for b in bounds):
        return False
    return all(abs(float(b)) <= math.pi + RADIAN_MARGIN for b in bounds if b is not None)


def readings_look_like_radians(q_deg: np.ndarray, prismatic: np.ndarray | None = None) -> bool:
    """Many readings, all within ±π degrees, yet not all zero: radians given as degrees
    (``prismatic``: mask (n,) of joint columns in mm, left out)."""
    q = np.asarray(q_deg, dtype=float)
    if q.ndim != 2 or q.shape[0] < MIN_POSES_FOR_RADIAN_CHECK:
        return False
    if prismatic is not None:
        q = q[:, ~np.asarray(prismatic, dtype=bool)]
        if q.size == 0:
            return False
    spread = np.abs(q).max()
    return bool(0 < spread <= math.pi + RADIAN_MARGIN)


def radian_warnings(model: RobotModel, q_deg: np.ndarray | None = None) -> list[str]:
    """Sentences for a robot or readings that look like radians (empty when neither does)."""
    out = []
    if robot_looks_like_radians(model):
        limits = model.joint_limits_deg()
        out.append(
            f"the robot's joint limits all lie within ±π (e.g. [{limits[0, 0]:g}, "
            f"{limits[0, 1]:g}]): they look like radians, but limits are in degrees"
        )
    if q_deg is not None and readings_look_like_radians(q_deg, model.prismatic()):
        angles = np.asarray(q_deg, dtype=float)[:, ~model.prismatic()]
        out.append(
            f"every joint angle lies within ±{math.pi:.4g} ({np.abs(angles).max():.3g} at most):"
            " they look like radians, but joint readings are in degrees"
        )
    return out
