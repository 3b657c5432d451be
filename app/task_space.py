"""Criterion ``I`` of ``POST /v1/selections``: request → one engine call → response body.

The router hands over the validated request with the candidates already converted; this module
resolves ``measured`` (candidate ids or poses) into the prior, calls
:func:`core.task_space_selection.select_for_work` and converts its result.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.convert import check_joint_counts, core_noise, finite_or_none, floats, indices_out
from app.errors import InputError, NotFoundError
from app.runner import in_thread
from app.schemas.selections import SelectionRequest
from core.robot import RobotModel
from core.task_space_selection import TaskSpaceSelection, WorkSpec


async def calibration_poses(body: SelectionRequest, store: Any) -> list[tuple[list[float], str]]:
    """``(q, measure)`` of the measurements of ``body.calibration_id`` (404 when unknown)."""
    if body.calibration_id is None:
        return []
    request = await in_thread(store.get_request, "calibration", body.calibration_id)
    if request is None:
        given = body.calibration_id
        raise NotFoundError(f"calibration_id: no stored calibration with id {given!r}")
    return [
        ([float(v) for v in m["q"]], str(m.get("measure", "position")))
        for m in request.get("measurements", [])
    ]


def measured_arrays(
    model: RobotModel,
    body: SelectionRequest,
    ids: list[str],
    q: np.ndarray,
    kinds: np.ndarray,
    calibrated: list[tuple[list[float], str]] | None = None,
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """``(q (K, n), kinds (K,), candidate positions measured)`` of ``body.measured``.

    An id names a candidate (422 naming the entry when no candidate has it, or it is listed
    twice); a pose object is taken as given (its joint count checked).
    """
    position = {pose_id: i for i, pose_id in enumerate(ids)}
    rows_q: list[np.ndarray] = []
    rows_k: list[str] = []
    used: list[int] = []
    objects = [m for m in body.measured or [] if not isinstance(m, str)]
    if objects:
        check_joint_counts(model, [m.q for m in objects], ("body", "measured"), "q")
    for k, item in enumerate(body.measured or []):
        if isinstance(item, str):
            if item not in position:
                raise InputError(("body", "measured", k), f"no candidate has the id {item!r}")
            i = position[item]
            if i in used:
                raise InputError(("body", "measured", k), f"candidate {item!r} is listed twice")
            used.append(i)
            rows_q.append(q[i])
            rows_k.append(str(kinds[i]))
        else:
            rows_q.append(np.asarray(item.q, dtype=float))
            rows_k.append(item.measure)
    if calibrated:
        check_joint_counts(model, [c[0] for c in calibrated], ("body", "calibration_id"), "q")
        rows_q.extend(np.asarray(c[0], dtype=float) for c in calibrated)
        rows_k.extend(c[1] for c in calibrated)
    n = model.n_joints
    mq = np.array(rows_q, dtype=float).reshape(len(rows_q), n)
    return mq, np.array(rows_k, dtype="<U8"), used


def work_spec(body: SelectionRequest) -> WorkSpec | None:
    work = body.work
    if work is None:  # D without work (the validator requires it for I)
        return None
    return WorkSpec(
        q_deg=None if work.q is None else np.asarray(work.q, dtype=float),
        box_min_mm=None if work.box is None else work.box.min,
        box_max_mm=None if work.box is None else work.box.max,
        count=work.count,
        orientation_mm_per_deg=work.orientation_mm_per_deg,
        seed=work.seed,
    )


def run_args(
    model: RobotModel,
    body: SelectionRequest,
    ids: list[str],
    q: np.ndarray,
    kinds: np.ndarray,
    required: list[int],
    names: list[str] | None,
    time_limit_s: float,
    calibrated: list[tuple[list[float], str]] | None = None,
    seed: int | None = None,
) -> tuple[tuple[Any, ...], dict[str, Any], list[int]]:
    """Arguments of :func:`select_for_work`, and the candidate positions it chooses from
    (the candidates not already measured)."""
    if body.criterion == "I" and body.noise is None:
        raise InputError(
            ("body", "noise"),
            "criterion 'I' predicts the TCP error in mm and needs 'noise' (position_mm,"
            " orientation_deg)",
        )
    mq, mk, used = measured_arrays(model, body, ids, q, kinds, calibrated)
    for k, i in enumerate(required):
        if i in used:
            raise InputError(
                ("body", "required", k), f"candidate {ids[i]!r} is also listed as measured"
            )
    keep = [i for i in range(len(ids)) if i not in set(used)]
    if body.count is not None and body.count > len(keep):
        raise InputError(
            ("body", "count"),
            f"count ({body.count}) is larger than the candidates not yet measured ({len(keep)})",
        )
    where = {i: k for k, i in enumerate(keep)}
    args = (model, q[keep], kinds[keep], work_spec(body), core_noise(body.noise))
    kwargs: dict[str, Any] = {
        "criterion": body.criterion,
        "count": body.count,
        "target_rms_mm": body.target_rms_mm,
        "measured_q_deg": mq if len(mq) else None,
        "measured_kinds": mk if len(mk) else "position",
        "required": tuple(where[i] for i in required),
        "parameters": names,
        "method": body.method,
        "time_limit_s": time_limit_s,
        "seed": body.seed if seed is None else seed,
        "with_accuracy_map": body.accuracy_map,
        "refine": body.refine,
    }
    return args, kwargs, keep


def task_space_body(result: TaskSpaceSelection, ids: list[str], keep: list[int]) -> dict[str, Any]:
    """The response body (without id/created_at) of a task-space selection."""
    selected = [keep[int(i)] for i in result.selected]
    b = result.bound
    if result.criterion == "I":
        var = result.predicted_rms_mm**2
        bound = {
            "logdet_upper": None,
            "d_efficiency": None,
            "method": b.method,
            "status": b.status,
            "gap": finite_or_none(b.relaxed - b.bound),
            "criterion_bound": finite_or_none(b.bound),
            "criterion_efficiency": finite_or_none(min(1.0, b.bound / var)) if var > 0 else None,
        }
    else:  # D on top of the measured poses: logdet and its bound include the prior
        bound = {
            "logdet_upper": finite_or_none(result.logdet_upper),
            "d_efficiency": finite_or_none(result.d_efficiency),
            "method": b.method,
            "status": b.status,
            "gap": finite_or_none(b.bound - b.relaxed),
            "criterion_bound": None,
            "criterion_efficiency": None,
        }
    out: dict[str, Any] = {
        "selected": [ids[i] for i in selected],
        "selected_index": selected,
        "indices": indices_out(result.indices),
        "bound": bound,
        "logdet": finite_or_none(result.logdet),
        "parameters": list(result.parameters),
        "unidentifiable": list(result.unidentifiable),
        "criterion": result.criterion,
        "method": result.method,
        "status": result.status,
        "message": result.message,
        "time_limited": result.status == "time_limit",
        "iterations": int(result.iterations),
        "elapsed_s": float(result.elapsed_s),
        "count": int(result.count),
        "n_candidates": len(ids),
        "warnings": [str(w) for w in result.warnings],
        "predicted_rms_mm": finite_or_none(result.predicted_rms_mm),
        "predicted_rms_lower_mm": finite_or_none(result.predicted_rms_lower_mm),
        "efficiency": finite_or_none(result.efficiency),
        "prior_rms_mm": finite_or_none(result.prior_rms_mm),
        "count_lower": result.count_lower,
        "n_work_poses": None if result.work_q_deg is None else int(result.work_q_deg.shape[0]),
    }
    if result.accuracy is not None:
        a = result.accuracy
        out["accuracy_map"] = {
            "tcp_mm": floats(a.tcp_mm),
            "std_before_mm": floats(a.std_before_mm),
            "std_after_mm": floats(a.std_after_mm),
        }
    if result.refinement is not None:
        r = result.refinement
        out["refinement"] = {
            "q": floats(r.q_deg),
            "rms_before_mm": float(np.sqrt(r.variance_before_mm2)),
            "rms_after_mm": float(np.sqrt(r.variance_after_mm2)),
            "gain": float(r.gain),
            "status": r.status,
        }
    return out
