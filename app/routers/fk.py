"""``/v1/fk``: forward kinematics."""

from __future__ import annotations

from fastapi import APIRouter

from app.body import offloaded_body
from app.convert import check_count, check_joint_counts
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import at
from app.limits import checked_poses
from app.schemas.common import Frame
from app.schemas.fk import FKRequest, FKResponse
from core.kinematics import tcp_frames

router = APIRouter(prefix="/v1/fk", tags=["kinematics"])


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
    frames = await runner.run("fk", tcp_frames, model, q)
    keys = ("x", "y", "z", "rx", "ry", "rz")
    return FKResponse(
        frames=[Frame(**dict(zip(keys, row, strict=True))) for row in frames.tolist()]
    )
