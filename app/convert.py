"""Conversions between API shapes (plain dicts / pydantic models) and core objects."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.errors import InputError, at
from app.schemas.common import Noise, Pose, Robot
from core.identifiability import Dependency
from core.measurements import Noise as CoreNoise
from core.observability import Indices
from core.robot import RobotModel


def robot_model(
    robot: Robot | dict[str, Any], where: Sequence[str | int] = ("robot",)
) -> RobotModel:
    """A core model from the API's Robot shape; problems → 422 at ``where``."""
    data = robot.model_dump(exclude_none=True) if isinstance(robot, Robot) else robot
    with at(*where):
        return RobotModel.from_dict(data)


def core_noise(noise: Noise | None) -> CoreNoise | None:
    """The core's Noise, or None."""
    if noise is None:
        return None
    with at("noise"):
        return CoreNoise(position_mm=noise.position_mm, orientation_deg=noise.orientation_deg)


def pose_arrays(
    model: RobotModel, poses: Sequence[Pose], where: str
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``(ids, q_deg (N, n), kinds (N,))`` of poses; ids default to the index as a string."""
    n = model.n_joints
    for i, pose in enumerate(poses):
        if len(pose.q) != n:
            raise InputError(
                ("body", where, i, "q"),
                f"expected {n} joint values (the robot has {n} joints), got {len(pose.q)}",
            )
    ids = [str(i) if p.id is None else p.id for i, p in enumerate(poses)]
    seen: dict[str, int] = {}
    for i, pose_id in enumerate(ids):
        if pose_id in seen:
            raise InputError(
                ("body", where, i, "id"),
                f"pose id {pose_id!r} is used twice (poses {seen[pose_id]} and {i})",
            )
        seen[pose_id] = i
    q = np.array([p.q for p in poses], dtype=float).reshape(len(poses), n)
    kinds = np.array([p.measure for p in poses], dtype="<U8")
    return ids, q, kinds


def parameter_names(model: RobotModel, names: Sequence[str] | None) -> list[str] | None:
    """Validated parameter names (422 naming unknown ones), or None."""
    if names is None:
        return None
    with at("parameters"):
        return model.check_parameter_names(names)


def finite_or_none(value: float) -> float | None:
    """``value`` as a float, or None when it is NaN or infinite (JSON has no such numbers)."""
    value = float(value)
    return value if math.isfinite(value) else None


def indices_out(indices: Indices) -> dict[str, float | None]:
    """The API's Indices: O1..O5 and logdet (null when −∞)."""
    out: dict[str, float | None] = {k: float(v) for k, v in indices.as_dict().items()}
    out["logdet"] = finite_or_none(indices.logdet)
    return out


def floats(values: Any) -> list[Any]:
    """A nested list of JSON-safe floats (NaN/∞ → null) from an array."""
    arr = np.asarray(values, dtype=float)
    out = np.where(np.isfinite(arr), arr, np.nan).tolist()

    def fix(v: Any) -> Any:
        if isinstance(v, list):
            return [fix(x) for x in v]
        return None if v != v else v

    return fix(out)


def dependencies_out(dependencies: Sequence[Dependency]) -> list[dict[str, Any]]:
    """``[{"name", "combination", "coefficients"}]`` of dependent parameters."""
    return [
        {
            "name": d.name,
            "combination": list(d.combination),
            "coefficients": [float(c) for c in d.coefficients],
        }
        for d in dependencies
    ]
