"""``/v1/observability``: indices and identifiable set of a pose set."""

from __future__ import annotations

from fastapi import APIRouter

from app.analysis import observability
from app.body import offloaded_body
from app.convert import check_count, core_noise, parameter_names, pose_arrays
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import at
from app.limits import checked_poses
from app.schemas.observability import ObservabilityRequest, ObservabilityResponse

router = APIRouter(prefix="/v1/observability", tags=["observability"])


@router.post("", response_model=ObservabilityResponse, summary="Observability of a pose set")
@offloaded_body
async def evaluate(
    body: ObservabilityRequest, store: StoreDep, runner: RunnerDep, settings: SettingsDep
) -> ObservabilityResponse:
    """O1–O5, logdet, the identifiable parameters, and (with noise) the predicted RMS."""
    check_count(len(body.poses), settings.max_candidates, ("body", "poses"), "poses")
    model = await resolve_robot(body, store)
    ids, q, kinds = pose_arrays(model, body.poses, "poses")
    checked_poses(model, q, ids, "poses", body.allow_outside_limits)
    names = parameter_names(model, body.parameters)
    noise = core_noise(body.noise)
    with at():
        return await runner.run("observability", observability, model, q, kinds, names, noise)
