"""``/v1/selections``: choose measurement poses; stored and readable by id."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query

from app.body import offloaded_body
from app.convert import check_count, core_noise, parameter_names, pose_arrays
from app.db import new_id
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import InputError, NotFoundError, at
from app.runner import in_thread
from app.schemas.common import StoredList
from app.schemas.selections import SelectionRequest, SelectionResponse
from core.selection import DEFAULT_SEED, select_poses

router = APIRouter(prefix="/v1/selections", tags=["selections"])

ResultId = Annotated[str, Path(max_length=64, description="A stored selection's id.")]


def required_indices(ids: list[str], required: list[str]) -> list[int]:
    """Positions of the required ids among the candidate ids (422 naming an unknown one)."""
    position = {pose_id: i for i, pose_id in enumerate(ids)}
    out: list[int] = []
    for k, pose_id in enumerate(required):
        if pose_id not in position:
            raise InputError(("body", "required", k), f"no candidate has the id {pose_id!r}")
        if position[pose_id] in out:
            raise InputError(("body", "required", k), f"candidate {pose_id!r} is required twice")
        out.append(position[pose_id])
    return out


@router.post("", response_model=SelectionResponse, summary="Select poses")
@offloaded_body
async def create_selection(
    body: SelectionRequest, store: StoreDep, runner: RunnerDep, settings: SettingsDep
) -> dict[str, Any]:
    """Select ``count`` of the candidates maximizing the criterion; stored before answering."""
    check_count(len(body.candidates), settings.max_candidates, ("body", "candidates"), "candidates")
    if body.count > len(body.candidates):
        raise InputError(
            ("body", "count"),
            f"count ({body.count}) is larger than the number of candidates"
            f" ({len(body.candidates)})",
        )
    model = await resolve_robot(body, store)
    ids, q, kinds = pose_arrays(model, body.candidates, "candidates")
    required = required_indices(ids, body.required)
    if len(required) > body.count:
        raise InputError(
            ("body", "required"),
            f"{len(required)} required candidates do not fit in count ({body.count})",
        )
    names = parameter_names(model, body.parameters)
    limit = min(body.time_limit_s or settings.max_time_limit_s, settings.max_time_limit_s)
    with at():
        result = await runner.run(
            "selection",
            select_poses,
            model,
            q,
            kinds,
            body.count,
            criterion=body.criterion,
            method=body.method,
            required=tuple(required),
            parameters=names,
            noise=core_noise(body.noise),
            time_limit_s=limit,
            seed=DEFAULT_SEED if body.seed is None else body.seed,
        )
    response = SelectionResponse.from_result(
        result, ids, id=new_id(), created_at=datetime.now(UTC).isoformat()
    )
    out = response.model_dump(mode="json")
    request = await in_thread(body.model_dump, mode="json", exclude_none=True)
    await in_thread(store.put_result, "selection", response.id, request, out)
    return out


@router.get("", response_model=StoredList, summary="List stored selections")
async def list_selections(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="Most ids returned.")] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9, description="Ids skipped first.")] = 0,
) -> dict[str, Any]:
    """Ids of stored selections, newest first."""
    return {"items": await in_thread(store.list_results, "selection", limit, offset)}


@router.get("/{selection_id}", response_model=SelectionResponse, summary="Read a selection")
async def get_selection(selection_id: ResultId, store: StoreDep) -> dict[str, Any]:
    """The stored selection exactly as it was returned, or 404."""
    result = await in_thread(store.get_result, "selection", selection_id)
    if result is None:
        raise NotFoundError(f"no stored selection with id {selection_id!r}")
    return result
