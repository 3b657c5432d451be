"""``/v1/candidates``: candidate poses within the joint limits (and a TCP box)."""

from __future__ import annotations

from fastapi import APIRouter

from app.convert import check_count
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import at
from app.schemas.candidates import CandidatesRequest, CandidatesResponse
from core.candidates import generate_candidates

router = APIRouter(prefix="/v1/candidates", tags=["candidates"])


@router.post("", response_model=CandidatesResponse, summary="Generate candidate poses")
async def generate(
    body: CandidatesRequest, store: StoreDep, runner: RunnerDep, settings: SettingsDep
) -> CandidatesResponse:
    """Joint readings uniform within the joint limits; with ``box``, only poses whose TCP is
    inside it (fewer than ``count`` when the box rejects too many: see ``warnings``)."""
    check_count(body.count, settings.max_candidates, ("body", "count"), "candidates")
    model = await resolve_robot(body, store)
    box_min = None if body.box is None else body.box.min
    box_max = None if body.box is None else body.box.max
    with at():
        result = await runner.run(
            "candidates",
            generate_candidates,
            model,
            body.count,
            kinds=body.measure,
            seed=body.seed,
            box_min_mm=box_min,
            box_max_mm=box_max,
        )
    return CandidatesResponse.from_result(result)
