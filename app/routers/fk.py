"""``/v1/fk``: forward kinematics."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.body import offloaded_body
from app.convert import check_count, check_joint_counts
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import at
from app.limits import checked_poses
from app.schemas.common import Frame
from app.schemas.fk import FKRequest, FKResponse
from core.compliance import model_loads, robot_forward_kinematics
from core.frames import frame_from_transform
from core.kinematics import tcp_frames
from core.robot import RobotModel

router = APIRouter(prefix="/v1/fk", tags=["kinematics"])


def _frames(model: RobotModel, q: Any, loads: Any) -> Any:
    """TCP frames (mm, degrees) of the robot, deflected under ``loads`` by its compliances."""
    return frame_from_transform(robot_forward_kinematics(model, q, loads))


@router.post("", response_model=FKResponse, summary="TCP frames for joint readings")
@offloaded_body
async def forward(
    body: FKRequest, store: StoreDep, runner: RunnerDep, settings: SettingsDep
) -> FKResponse:
    """``T(q) = Base · A_1 ··· A_n · Tool`` per pose; frames in mm and degrees."""
    check_count(len(body.q), settings.max_candidates, ("body", "q"), "poses")
    model = await resolve_robot(body, store)
    check_joint_counts(model, body.q, ("body", "q"), None)
    with at("q"):
        q = model.check_q(body.q)
    ids = [str(i) for i in range(q.shape[0])]
    checked_poses(model, q, ids, "q", body.allow_outside_limits, nested=False)
    if body.payload_kg is None:
        frames = await runner.run("fk", tcp_frames, model, q)
    else:
        with at():
            loads = model_loads(model, body.payload_kg, q.shape[0])
        frames = await runner.run("fk", _frames, model, q, loads)
    keys = ("x", "y", "z", "rx", "ry", "rz")
    return FKResponse(
        frames=[Frame(**dict(zip(keys, row, strict=True))) for row in frames.tolist()]
    )
