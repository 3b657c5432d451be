"""``/v1/compensation``: joint commands corrected with a calibrated model."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter

from app.body import offloaded_body
from app.convert import check_count, check_joint_counts
from app.db import Store
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import InputError, at
from app.runner import in_thread
from app.schemas.common import RobotRef
from app.schemas.compensation import CompensationRequest, CompensationResponse
from core.compensation import compensate

router = APIRouter(prefix="/v1/compensation", tags=["compensation"])


async def _nominal_of_calibrated(robot_id: str, store: Store) -> str | None:
    """The nominal robot id a stored calibration ``cal-<id>`` started from (None otherwise)."""
    if not robot_id.startswith("cal-"):
        return None
    stored = await in_thread(store.get_result, "calibration", robot_id.removeprefix("cal-"))
    nominal_id = None if stored is None else stored.get("nominal_robot_id")
    if nominal_id is None:
        raise InputError(
            ("body", "nominal_robot_id"),
            f"the calibration behind {robot_id!r} names no stored nominal robot; "
            "give 'nominal' or 'nominal_robot_id'",
        )
    return nominal_id


@router.post("", response_model=CompensationResponse, summary="Corrected joint commands")
@offloaded_body
async def compensate_targets(
    body: CompensationRequest, store: StoreDep, runner: RunnerDep, settings: SettingsDep
) -> CompensationResponse:
    """Commands that bring the calibrated robot's TCP to the targets (or to where the nominal
    model would put it for the nominal commands ``q``)."""
    n_targets = len(body.targets) if body.targets is not None else len(body.q or [])
    where = "targets" if body.targets is not None else "q"
    check_count(n_targets, settings.max_candidates, ("body", where), "targets")
    if n_targets == 0:
        raise InputError(("body",), "no targets given")
    model = await resolve_robot(body, store)
    nominal = None
    nominal_id = body.nominal_robot_id
    if body.nominal is None and nominal_id is None and body.q is not None and body.robot_id:
        nominal_id = await _nominal_of_calibrated(body.robot_id, store)
    if body.nominal is not None or nominal_id is not None:
        ref = RobotRef(robot=body.nominal, robot_id=nominal_id)
        nominal = await resolve_robot(ref, store, "nominal_robot_id")
        if nominal.n_joints != model.n_joints:
            raise InputError(
                ("body", "nominal"),
                f"the nominal model has {nominal.n_joints} joints, the calibrated {model.n_joints}",
            )
    targets = q_nominal = None
    if body.targets is not None:
        keys = ("x", "y", "z", "rx", "ry", "rz") if body.match == "pose" else ("x", "y", "z")
        targets = np.array([[getattr(t, k) for k in keys] for t in body.targets], dtype=float)
    if body.q is not None:
        check_joint_counts(model, body.q, ("body", "q"), None)
        q_nominal = np.array(body.q, dtype=float)
    with at():
        result = await runner.run(
            "compensation",
            compensate,
            model,
            targets_frames=targets,
            q_nominal_deg=q_nominal,
            nominal=nominal,
            tolerance_mm=body.tolerance_mm,
            max_iterations=body.max_iterations,
            match=body.match,
            payload_kg=None if body.payload_kg is None else np.asarray(body.payload_kg, float),
        )
    return CompensationResponse.from_result(result)
