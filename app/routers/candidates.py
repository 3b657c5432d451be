"""``/v1/candidates``: candidate poses within the joint limits (a TCP box, the cell)."""

from __future__ import annotations

from fastapi import APIRouter

from app.cell import at_field, core_cell, has_cell
from app.convert import check_count
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import at
from app.schemas.candidates import CandidatesRequest, CandidatesResponse
from core.candidates import generate_candidates, generate_feasible_candidates

router = APIRouter(prefix="/v1/candidates", tags=["candidates"])


@router.post("", response_model=CandidatesResponse, summary="Generate candidate poses")
async def generate(
    body: CandidatesRequest, store: StoreDep, runner: RunnerDep, settings: SettingsDep
) -> CandidatesResponse:
    """Joint readings uniform within the joint limits; with ``box``, only poses whose TCP is
    inside it (fewer than ``count`` when the box rejects too many: see ``warnings``); with
    ``instrument``, ``obstacles`` or ``link_radii_mm``, exactly ``count`` poses the cell can
    measure, the rejected draws counted by reason (422 at ``count`` when too few exist)."""
    check_count(body.count, settings.max_candidates, ("body", "count"), "candidates")
    model = await resolve_robot(body, store)
    box_min = None if body.box is None else body.box.min
    box_max = None if body.box is None else body.box.max
    if has_cell(body):
        cell = core_cell(body)
        with at_field():
            feasible = await runner.run(
                "candidates",
                generate_feasible_candidates,
                model,
                body.count,
                cell,
                kinds=body.measure,
                seed=body.seed,
                box_min_mm=box_min,
                box_max_mm=box_max,
            )
        return CandidatesResponse.from_result(feasible)
    with at():
        result = await runner.run(
            "candidates",
            generate_candidates,
            model,
            body.count,
            kinds=body.measure or "position",
            seed=body.seed,
            box_min_mm=box_min,
            box_max_mm=box_max,
        )
    return CandidatesResponse.from_result(result)
