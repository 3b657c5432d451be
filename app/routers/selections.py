"""``/v1/selections``: choose measurement poses; stored and readable by id."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Path, Query
from fastapi.responses import Response

from app.body import offloaded_body
from app.convert import (
    check_count,
    core_noise,
    finite_or_none,
    indices_out,
    parameter_names,
    pose_arrays,
)
from app.db import new_id
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import InputError, NotFoundError, at
from app.limits import checked_poses
from app.responses import finite_json
from app.runner import in_thread
from app.schemas.common import StoredList
from app.schemas.selections import SelectionRequest, SelectionResponse
from core.measurement_io import format_plan_csv
from core.measuring_order import measuring_order
from core.selection import select_poses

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


def _opt(value: float | None) -> float | None:
    return None if value is None else finite_or_none(value)


def select_in_measuring_order(
    model: Any, q: np.ndarray, kinds: np.ndarray, count: int, **options: Any
) -> tuple[Any, np.ndarray]:
    """``select_poses``, then the order to measure the selected poses in (core.measuring_order):
    the result and the candidate positions in measuring order."""
    result = select_poses(model, q, kinds, count, **options)
    chosen = np.asarray(result.selected, dtype=int)
    return result, chosen[measuring_order(q[chosen]).order]


def selection_body(
    result: Any,
    ids: list[str],
    count: int,
    q: np.ndarray | None = None,
    kinds: np.ndarray | None = None,
    order: np.ndarray | None = None,
) -> dict[str, Any]:
    """The response body (without id/created_at) of a core ``SelectionResult``; with the
    candidates' ``q``, ``kinds`` and the measuring ``order``, the selected poses themselves."""
    selected = [int(i) for i in result.selected]
    poses = []
    if q is not None and kinds is not None and order is not None:
        poses = [
            {"id": ids[int(i)], "q": [float(v) for v in q[int(i)]], "measure": str(kinds[int(i)])}
            for i in order
        ]
    bound = None
    if result.bound is not None:
        bound = {
            "logdet_upper": _opt(result.bound.logdet_upper),
            "d_efficiency": _opt(result.bound.d_efficiency),
            "method": str(result.bound.method),
            "status": str(getattr(result.bound, "status", "")) or None,
            "gap": _opt(getattr(result.bound, "gap", None)),
            "criterion_bound": _opt(getattr(result.bound, "criterion_bound", None)),
            "criterion_efficiency": _opt(getattr(result.bound, "criterion_efficiency", None)),
        }
    return {
        "selected": [ids[i] for i in selected],
        "selected_index": selected,
        "poses": poses,
        "indices": indices_out(result.indices),
        "bound": bound,
        "logdet": finite_or_none(result.logdet),
        "parameters": list(result.parameters),
        "unidentifiable": list(result.unidentifiable),
        "criterion": str(result.criterion),
        "method": str(result.method),
        "status": str(result.status),
        "time_limited": bool(result.time_limited),
        "iterations": int(result.iterations),
        "elapsed_s": float(result.elapsed_s),
        "count": count,
        "n_candidates": len(ids),
        "warnings": [str(w) for w in result.warnings],
    }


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
    unit_warnings = checked_poses(model, q, ids, "candidates", body.allow_outside_limits)
    required = required_indices(ids, body.required)
    if len(required) > body.count:
        raise InputError(
            ("body", "required"),
            f"{len(required)} required candidates do not fit in count ({body.count})",
        )
    names = parameter_names(model, body.parameters)
    limit = min(body.time_limit_s or settings.max_time_limit_s, settings.max_time_limit_s)
    with at():
        result, order = await runner.run(
            "selection",
            select_in_measuring_order,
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
            seed=body.seed,
        )
    out = {
        "id": new_id(),
        **selection_body(result, ids, body.count, q, kinds, order),
        "created_at": datetime.now(UTC).isoformat(),
    }
    out["warnings"] = unit_warnings + out["warnings"]
    request = await in_thread(body.model_dump, mode="json", exclude_none=True)
    out = finite_json(out)
    await in_thread(store.put_result, "selection", out["id"], request, out)
    return out


@router.get("", response_model=StoredList, summary="List stored selections")
async def list_selections(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="Most ids returned.")] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9, description="Ids skipped first.")] = 0,
) -> dict[str, Any]:
    """Ids of stored selections, newest first."""
    return {"items": await in_thread(store.list_results, "selection", limit, offset)}


async def _stored(store: Any, selection_id: str) -> dict[str, Any]:
    result = await in_thread(store.get_result, "selection", selection_id)
    if result is None:
        raise NotFoundError(f"no stored selection with id {selection_id!r}")
    return result


@router.get("/{selection_id}", response_model=SelectionResponse, summary="Read a selection")
async def get_selection(selection_id: ResultId, store: StoreDep) -> dict[str, Any]:
    """The stored selection exactly as it was returned, or 404."""
    return await _stored(store, selection_id)


@router.get(
    "/{selection_id}/plan.csv",
    response_class=Response,
    summary="The measuring plan as CSV",
    responses={
        200: {
            "content": {"text/csv": {}},
            "description": "The calibration upload's CSV columns (id,q1..qn,measure,"
            "value1..value6), one row per selected pose in measuring order, value cells empty.",
        }
    },
)
async def selection_plan(selection_id: ResultId, store: StoreDep) -> Response:
    """The selected poses as the file to fill in at the robot and upload to
    ``POST /v1/calibrations/csv`` (core.measurement_io's format; the ids are the poses' ids)."""
    stored = await _stored(store, selection_id)
    poses = stored.get("poses") or []
    if not poses:
        raise NotFoundError(f"selection {selection_id!r} was stored without its poses (older)")
    text = format_plan_csv(
        [p["id"] for p in poses], np.array([p["q"] for p in poses]), [p["measure"] for p in poses]
    )
    return Response(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="plan-{selection_id}.csv"'},
    )
