"""``/v1/selections``: choose measurement poses; stored and readable by id."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Path, Query
from fastapi.responses import Response

from app.body import offloaded_body
from app.cell import (
    at_field,
    core_cell,
    counts_out,
    has_cell,
    order_kwargs,
    order_out,
    preview_png,
    rejected_out,
)
from app.convert import check_count, core_noise, parameter_names, pose_arrays
from app.db import result_id
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import InputError, NotFoundError, at
from app.limits import checked_poses
from app.runner import engine_progress_callback, in_thread
from app.schemas.cell import OrderOptions
from app.schemas.common import RobotRef, StoredList
from app.schemas.selections import SelectionRequest, SelectionResponse
from app.task_space import calibration_poses, run_args, task_space_body
from core.feasibility import check_poses
from core.measurement_io import format_plan_csv
from core.ordering import order_poses
from core.robot import RobotModel
from core.selection import DEFAULT_SEED, select_poses
from core.task_space_selection import select_for_work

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
    if body.count is not None and body.count > len(body.candidates):
        raise InputError(
            ("body", "count"),
            f"count ({body.count}) is larger than the number of candidates"
            f" ({len(body.candidates)})",
        )
    model = await resolve_robot(body, store)
    ids, q, kinds = pose_arrays(model, body.candidates, "candidates")
    unit_warnings = checked_poses(model, q, ids, "candidates", body.allow_outside_limits)
    required = required_indices(ids, body.required)
    if body.count is not None and len(required) > body.count:
        raise InputError(
            ("body", "required"),
            f"{len(required)} required candidates do not fit in count ({body.count})",
        )
    keep = np.arange(len(ids))
    cell_out: dict[str, Any] = {}
    cell = core_cell(body) if has_cell(body) else None
    if cell is not None:
        # Re-check the candidates against the cell; select only among the measurable ones.
        with at_field():
            check = await runner.run("feasibility", check_poses, model, q, cell)
        cell_out = {
            "rejected": rejected_out(check, ids),
            "rejected_counts": counts_out(check.counts),
        }
        for k, index in enumerate(required):
            if not check.feasible[index]:
                raise InputError(
                    ("body", "required", k),
                    f"candidate {ids[index]!r} is not measurable in this cell "
                    f"({check.reason[index]})",
                )
        keep = np.flatnonzero(check.feasible)
        if body.count is not None and body.count > keep.size:
            why = ", ".join(f"{r} {n}" for r, n in check.counts.items() if n)
            raise InputError(
                ("body", "count"),
                f"count ({body.count}) is larger than the {keep.size} measurable candidates "
                f"(rejected: {why})",
            )
    position = {int(i): k for k, i in enumerate(keep)}
    names = parameter_names(model, body.parameters, body.compliance)
    payload = _payload_table(body)
    limit = min(body.time_limit_s or settings.max_time_limit_s, settings.max_time_limit_s)
    seed = DEFAULT_SEED if body.seed is None else body.seed
    sub_ids = [ids[i] for i in keep]
    created_at = datetime.now(UTC).isoformat()
    if body.criterion == "I" or any(
        v is not None for v in (body.measured, body.work, body.calibration_id)
    ):
        # task space and the next best poses (issue 13): app/task_space.py converts
        if body.compliance or payload is not None:
            # core.task_space_selection builds geometric blocks only (no payload rows)
            raise InputError(
                ("body", "compliance" if body.compliance else "candidates"),
                "joint compliance and candidate payloads are not supported with criterion 'I',"
                " 'work', 'measured' or 'calibration_id'; use criterion D, E or A",
            )
        calibrated = await calibration_poses(body, store)
        args, kwargs, keep_i = run_args(
            model,
            body,
            sub_ids,
            q[keep],
            kinds[keep],
            [position[i] for i in required],
            names,
            limit,
            calibrated,
            seed,
        )
        with at():
            result_i = await runner.run(
                "selection",
                select_for_work,
                *args,
                **kwargs,
                progress=engine_progress_callback(),
            )
        base = task_space_body(result_i, sub_ids, keep_i)
        base |= {"id": result_id(), "created_at": created_at}
        chosen = [int(keep[i]) for i in base["selected_index"]]
    else:
        assert body.count is not None  # the request validator requires it for D, E and A
        with at():
            result = await runner.run(
                "selection",
                select_poses,
                model,
                q[keep],
                kinds[keep],
                body.count,
                criterion=body.criterion,
                method=body.method,
                required=tuple(position[i] for i in required),
                parameters=names,
                noise=core_noise(body.noise),
                time_limit_s=limit,
                seed=seed,
                payload_kg=None if payload is None else [payload[int(i)] for i in keep],
                compliance=body.compliance,
                progress=engine_progress_callback(),
            )
        base = SelectionResponse.from_result(
            result, sub_ids, id=result_id(), created_at=created_at
        ).model_dump(mode="json")
        chosen = [int(keep[i]) for i in result.selected]
    # Always answer the poses in measuring order (issue 10): the request's order options, or
    # the defaults (no home pose, 90 deg/s per joint, 1 s solver limit) when none are given.
    options = order_kwargs(body.order or OrderOptions())
    options["time_limit_s"] = min(options["time_limit_s"], settings.max_time_limit_s)
    moves_checked = cell is not None and bool(cell.obstacles or body.link_radii_mm is not None)
    with at_field("order"):
        order = await runner.run(
            "ordering",
            order_poses,
            q[chosen],
            model=model if moves_checked else None,
            cell=cell if moves_checked else None,
            **options,
        )
    if body.order is not None:
        cell_out["order"] = order_out(order, [ids[i] for i in chosen])
    sequence = [chosen[k] for k in order.order.tolist()]
    cell_out["poses"] = [
        {"id": ids[i], "q": q[i].tolist(), "measure": str(kinds[i])}
        | ({} if payload is None else {"payload_kg": payload[i]})
        for i in sequence
    ]
    cell_out["warnings"] = [*unit_warnings, *base.get("warnings", [])]
    out = base | {"selected_index": chosen, "n_candidates": len(ids)}
    out = SelectionResponse.model_validate(out | cell_out).model_dump(mode="json")
    request = await in_thread(body.model_dump, mode="json", exclude_none=True)
    await in_thread(store.put_result, "selection", out["id"], request, out)
    return out


def _payload_table(body: SelectionRequest) -> list[list[float]] | None:
    """The candidates' payloads as one list of K per candidate (None: no payload given); a
    candidate without one carries 0 kg (K times)."""
    given = [c.payload_kg for c in body.candidates]
    if all(p is None for p in given):
        return None
    rows = [None if p is None else [p] if isinstance(p, float | int) else list(p) for p in given]
    k = max(len(row) for row in rows if row is not None)
    for i, row in enumerate(rows):
        if row is not None and len(row) != k:
            raise InputError(
                ("body", "candidates", i, "payload_kg"),
                f"expected {k} payload(s), as the other candidates, got {len(row)}",
            )
    return [[0.0] * k if row is None else row for row in rows]


def _masses(stored: float | list[float] | None) -> list[float]:
    """A stored pose's payloads as a list (kg; none stored: one row without payload)."""
    if stored is None:
        return [0.0]
    return [float(stored)] if isinstance(stored, int | float) else [float(m) for m in stored]


@router.get("", response_model=StoredList, summary="List stored selections")
async def list_selections(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="Most ids returned.")] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9, description="Ids skipped first.")] = 0,
) -> dict[str, Any]:
    """Ids of stored selections, newest first."""
    return {"items": await in_thread(store.list_results, "selection", limit, offset)}


@router.get(
    "/{selection_id}/accuracy.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "description": "A PNG figure."}},
    summary="Accuracy map of a selection",
)
async def get_accuracy_map(selection_id: ResultId, store: StoreDep) -> Response:
    """The work poses' TCPs coloured by the predicted TCP σ before and after the selection
    (a selection made with ``accuracy_map: true``; 404 otherwise)."""
    result = await in_thread(store.get_result, "selection", selection_id)
    if result is None:
        raise NotFoundError(f"no stored selection with id {selection_id!r}")
    amap = result.get("accuracy_map")
    if not amap:
        raise NotFoundError(
            f"selection {selection_id!r} has no accuracy map; select with criterion 'I' and"
            " accuracy_map: true"
        )
    from app.plots import figure_accuracy_map, png_bytes

    fig = figure_accuracy_map(amap["tcp_mm"], amap["std_before_mm"], amap["std_after_mm"])
    return Response(content=await in_thread(png_bytes, fig), media_type="image/png")


@router.get("/{selection_id}", response_model=SelectionResponse, summary="Read a selection")
async def get_selection(selection_id: ResultId, store: StoreDep) -> dict[str, Any]:
    """The stored selection exactly as it was returned, or 404."""
    result = await in_thread(store.get_result, "selection", selection_id)
    if result is None:
        raise NotFoundError(f"no stored selection with id {selection_id!r}")
    return result


@router.get(
    "/{selection_id}/preview.png",
    summary="3-D preview of a selection's cell",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "description": "A PNG figure."}},
)
async def get_preview(selection_id: ResultId, store: StoreDep) -> Response:
    """TCP positions of the candidates, the selected poses in measuring order, the rejected
    ones by reason, the tracker and the (axis-aligned) obstacle boxes, base frame."""
    result = await in_thread(store.get_result, "selection", selection_id)
    request = await in_thread(store.get_request, "selection", selection_id)
    if result is None or request is None:
        raise NotFoundError(f"no stored selection with id {selection_id!r}")
    model = await _stored_model(request, store)
    png = await in_thread(preview_png, model, request, result)
    return Response(content=png, media_type="image/png")


async def _stored_model(request: dict[str, Any], store: Any) -> RobotModel:
    """The nominal model a stored selection request used (inline or by id)."""
    return await resolve_robot(RobotRef.model_validate(_robot_part(request)), store)


def _robot_part(request: dict[str, Any]) -> dict[str, Any]:
    return {k: request[k] for k in ("robot", "robot_id") if k in request}


@router.get(
    "/{selection_id}/plan.csv",
    summary="The measuring plan of a selection (CSV)",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}, "description": "The plan, one row per pose."}},
)
async def get_plan(selection_id: ResultId, store: StoreDep) -> Response:
    """The selected poses in measuring order, in the calibration upload's CSV columns
    (``q1 … qn, measure, value1 … value6``): fill in the values and upload the file."""
    result = await in_thread(store.get_result, "selection", selection_id)
    if result is None:
        raise NotFoundError(f"no stored selection with id {selection_id!r}")
    poses = result.get("poses") or []
    if not poses:
        raise NotFoundError(f"selection {selection_id!r} was stored without its poses (older)")
    loads = [p.get("payload_kg") for p in poses]
    text = format_plan_csv(
        [p["id"] for p in poses],
        np.array([p["q"] for p in poses]),
        [p["measure"] for p in poses],
        payload_kg=None if all(m is None for m in loads) else [_masses(m) for m in loads],
    )
    return Response(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="plan-{selection_id}.csv"'},
    )
