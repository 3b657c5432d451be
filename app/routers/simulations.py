"""``/v1/simulations``: what a cell would measure on a simulated "real" robot at given poses or
at a stored selection's poses — measurements to try the calibration with, before a robot."""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import APIRouter
from fastapi.responses import Response

from app.body import offloaded_body
from app.convert import check_count, core_noise, pose_arrays
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import InputError, NotFoundError, at
from app.limits import checked_poses
from app.runner import in_thread
from app.schemas.common import Pose, RobotRef
from app.schemas.simulations import SimulationRequest, SimulationResponse
from core.measurement_io import expand_payloads, format_measurements_csv
from core.measurements import Noise as CoreNoise
from core.robot import RobotModel, example_names, load_example
from core.simulation import Perturbation, perturbed_robot, simulate

router = APIRouter(prefix="/v1/simulations", tags=["simulations"])


def simulated_measurements(
    real: RobotModel,
    q: np.ndarray,
    kinds: np.ndarray,
    noise: CoreNoise | None,
    seed: int | None,
    gross_count: int,
    gross_mm: float,
    payload_kg: np.ndarray | None = None,
) -> tuple[Any, np.ndarray]:
    """``core.simulation.simulate`` with ``gross_count`` blunders, each row under its payload
    (kg, (N,), or None): (measurements, gross mask)."""
    n = q.shape[0]
    if gross_count > n:
        raise InputError(
            ("body", "gross_errors", "count"),
            f"{gross_count} gross errors asked for, but there are only {n} measurements",
        )
    sim = simulate(
        real,
        q,
        kinds,
        noise,
        seed,
        gross_count / n,
        gross_mm if gross_count else 0.0,
        payload_kg=payload_kg,
    )
    return sim.measurements, sim.gross


async def _real_robot(body: SimulationRequest, nominal: RobotModel, store: Any) -> RobotModel:
    if body.real is not None or body.real_robot_id is not None:
        ref = RobotRef(robot=body.real, robot_id=body.real_robot_id)
        return await resolve_robot(ref, store, "real_robot_id")
    if body.perturbation is not None:
        p = body.perturbation
        with at("perturbation"):
            return perturbed_robot(nominal, Perturbation(p.length_mm, p.angle_deg, p.seed))
    if body.robot_id in example_names():
        return load_example(body.robot_id, "real")
    raise InputError(
        ("body", "real"),
        "the 'real' robot: give 'real', 'real_robot_id' or 'perturbation' (implied only for"
        f" the built-in examples {example_names()})",
    )


async def _poses(body: SimulationRequest, store: Any) -> tuple[list[Pose], np.ndarray | None]:
    """The poses to measure, one per row, and each row's payload (kg; None: no payloads). A
    stored selection's pose with K payloads is K rows (ids ``<id>.p1 …``, as in its plan.csv)."""
    if body.poses is not None:
        return body.poses, None
    stored = await in_thread(store.get_result, "selection", body.selection_id)
    if stored is None:
        raise NotFoundError(f"selection_id: no stored selection with id {body.selection_id!r}")
    saved = stored.get("poses") or []
    poses = [Pose(id=p["id"], q=p["q"], measure=p["measure"]) for p in saved]
    loads = [p.get("payload_kg") for p in saved]
    if all(m is None for m in loads):
        return poses, None
    masses = [[0.0] if m is None else m if isinstance(m, list) else [m] for m in loads]
    row_pose, row_ids, row_kg = expand_payloads(
        [p.id or str(i) for i, p in enumerate(poses)], masses
    )
    rows = [poses[i].model_copy(update={"id": row_ids[r]}) for r, i in enumerate(row_pose)]
    return rows, row_kg


@router.post(
    "",
    response_model=SimulationResponse,
    summary="Simulate measurements",
    responses={200: {"content": {"text/csv": {}}}},
)
@offloaded_body
async def create_simulation(
    body: SimulationRequest, store: StoreDep, runner: RunnerDep, settings: SettingsDep
) -> SimulationResponse | Response:
    """Measurements the 'real' robot gives at the poses, with noise and optional gross errors
    (core.simulation): JSON for POST /v1/calibrations, or the plan CSV filled in."""
    nominal = await resolve_robot(body, store)
    real = await _real_robot(body, nominal, store)
    if real.n_joints != nominal.n_joints:
        raise InputError(
            ("body", "real"),
            f"the 'real' robot has {real.n_joints} joints, the nominal {nominal.n_joints}",
        )
    poses, payload_kg = await _poses(body, store)
    where = "poses" if body.poses is not None else "selection_id"
    check_count(len(poses), settings.max_candidates, ("body", where), "poses")
    ids, q, kinds = pose_arrays(nominal, poses, where)
    checked_poses(nominal, q, ids, where, body.allow_outside_limits)
    gross = body.gross_errors
    with at():
        ms, gross_mask = await runner.run(
            "simulation",
            simulated_measurements,
            real,
            q,
            kinds,
            core_noise(body.noise),
            body.seed,
            0 if gross is None else gross.count,
            0.0 if gross is None else float(gross.size_mm),
            payload_kg,
        )
    if body.format == "csv":
        return Response(
            format_measurements_csv(ms, ids=ids),
            media_type="text/csv",
            headers={"Content-Disposition": 'attachment; filename="measured.csv"'},
        )
    return SimulationResponse.from_result(
        ms, ids=ids, real=real, gross=gross_mask, noise=body.noise
    )
