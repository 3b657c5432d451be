"""Conversions between API shapes (plain dicts / pydantic models) and core objects."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.errors import InputError, at
from app.responses import finite_or_none, floats  # noqa: F401 - the one NaN policy
from app.schemas.common import Indices as IndicesOut
from app.schemas.common import Noise, Pose, Robot
from app.schemas.observability import Dependency as DependencyOut
from core.identifiability import Dependency
from core.measurements import Noise as CoreNoise
from core.observability import Indices
from core.robot import Frame as CoreFrame
from core.robot import RobotModel
from core.urdf import robot_from_urdf


def robot_model(
    robot: Robot | dict[str, Any], where: Sequence[str | int] = ("robot",)
) -> RobotModel:
    """A core model from the API's Robot shape, or imported from ``{"urdf", "base_link"?,
    "tip_link"?, "tool"?, "name"?}`` when it has no joints; problems → 422 at ``where``."""
    data = robot.model_dump(exclude_none=True) if isinstance(robot, Robot) else robot
    with at(*where):
        if data.get("joints") is None and data.get("urdf") is not None:
            return robot_from_urdf(
                data["urdf"],
                name=data.get("name"),
                base_link=data.get("base_link"),
                tip_link=data.get("tip_link"),
                tool=CoreFrame.from_dict(data.get("tool"), "tool"),
            )
        return RobotModel.from_dict(data)


def core_noise(noise: Noise | None) -> CoreNoise | None:
    """The core's Noise, or None."""
    if noise is None:
        return None
    with at("noise"):
        return CoreNoise(position_mm=noise.position_mm, orientation_deg=noise.orientation_deg)


def check_count(n: int, limit: int, loc: tuple[str, ...], noun: str) -> None:
    """422 at ``loc`` when a request holds more than ``limit`` (OBSERVA_MAX_CANDIDATES) items."""
    if n > limit:
        raise InputError(
            loc, f"at most {limit} {noun} per request (OBSERVA_MAX_CANDIDATES), got {n}"
        )


def check_joint_counts(
    model: RobotModel, rows: Sequence[Sequence[float]], loc: tuple[str, ...], field: str | None
) -> None:
    """422 at ``loc + (i, field)`` for the first row whose joint count is not the robot's."""
    n = model.n_joints
    bad = next((i for i, row in enumerate(rows) if len(row) != n), None)
    if bad is not None:
        path = (*loc, bad) if field is None else (*loc, bad, field)
        raise InputError(
            path, f"expected {n} joint values (the robot has {n} joints), got {len(rows[bad])}"
        )


def unique_ids(given: Sequence[str | None], where: str, noun: str) -> list[str]:
    """Ids of a request's items (default: the index as a string); 422 on a repeated one."""
    ids = [str(i) if item_id is None else item_id for i, item_id in enumerate(given)]
    first: dict[str, int] = {}
    for i, item_id in enumerate(ids):
        if item_id in first:
            raise InputError(
                ("body", where, i, "id"),
                f"{noun} id {item_id!r} is used twice ({where} {first[item_id]} and {i})",
            )
        first[item_id] = i
    return ids


def pose_arrays(
    model: RobotModel, poses: Sequence[Pose], where: str
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``(ids, q_deg (N, n), kinds (N,))`` of poses; ids default to the index as a string."""
    n = model.n_joints
    check_joint_counts(model, [p.q for p in poses], ("body", where), "q")
    ids = unique_ids([p.id for p in poses], where, "pose")
    q = np.array([p.q for p in poses], dtype=float).reshape(len(poses), n)
    kinds = np.array([p.measure for p in poses], dtype="<U8")
    return ids, q, kinds


def parameter_names(model: RobotModel, names: Sequence[str] | None) -> list[str] | None:
    """Validated parameter names (422 naming unknown ones), or None."""
    if names is None:
        return None
    with at("parameters"):
        return model.check_parameter_names(names)


def indices_out(indices: Indices) -> dict[str, float | None]:
    """The API's Indices: O1..O5 and logdet (null when −∞); :meth:`IndicesOut.from_core`."""
    return IndicesOut.from_core(indices).model_dump()


def dependencies_out(dependencies: Sequence[Dependency]) -> list[dict[str, Any]]:
    """``[{"name", "combination", "coefficients"}]`` of dependent parameters."""
    return [DependencyOut.from_core(d).model_dump() for d in dependencies]
