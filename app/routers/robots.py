"""``/v1/robots``: stored robot models, reusable by ``robot_id``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import APIRouter, Path, Query
from fastapi.responses import Response

from app.convert import robot_model
from app.deps import StoreDep
from app.errors import InputError, NotFoundError
from app.runner import in_thread
from app.schemas.common import Problem
from app.schemas.robots import RobotCreate, StoredRobot
from core.dh_table import dh_table_csv
from core.errors import InputError as CoreInputError
from core.robot import RobotModel
from core.urdf import urdf_from_robot

router = APIRouter(prefix="/v1/robots", tags=["robots"])

RobotId = Annotated[str, Path(max_length=64, description="A stored robot's id, e.g. 'seed'.")]


def stored_robot(entry: dict) -> StoredRobot:
    """The API shape of a store entry (URDF robots: with ``j{i}`` → URDF joint names)."""
    robot = entry["robot"]
    names = None
    if robot.get("convention") == "urdf":
        names = {
            f"j{i}": j["name"] for i, j in enumerate(robot["joints"], start=1) if j.get("name")
        }
    return StoredRobot(
        id=entry["id"],
        source=entry["source"],
        created_at=entry["created_at"],
        joint_names=names,
        **robot,
    )


async def _stored_model(robot_id: str, store: StoreDep) -> RobotModel:
    entry = await in_thread(store.get_robot, robot_id)
    if entry is None:
        raise NotFoundError(f"no stored robot with id {robot_id!r}")
    return robot_model(entry["robot"])


async def _export(fn: Callable[[RobotModel], str], model: RobotModel, robot_id: str) -> str:
    """``fn(model)`` off the event loop; a model it cannot export → 422 at the path's id."""
    try:
        return await in_thread(fn, model)
    except CoreInputError as exc:
        raise InputError(("path", "robot_id"), f"robot {robot_id!r}: {exc}") from exc


@router.post(
    "",
    response_model=StoredRobot,
    summary="Store a robot model",
    responses={409: {"model": Problem, "description": "The given id is taken."}},
)
async def create_robot(body: RobotCreate, store: StoreDep) -> StoredRobot:
    """Validate and store a robot, or import one from a URDF; 409 if the given ``id`` is taken.
    A URDF robot keeps the document and its joint names (``joint_names`` maps j{i} to them)."""
    data = body.model_dump(exclude={"id"}, exclude_none=True)
    if "name" not in body.model_fields_set and body.joints is None:
        data.pop("name", None)  # an imported robot is named by its <robot name>
    model = await in_thread(robot_model, data, ())
    robot_id = await in_thread(store.put_robot, model.to_dict(), body.id)
    entry = await in_thread(store.get_robot, robot_id)
    return stored_robot(entry)


@router.get("", response_model=list[StoredRobot], summary="List stored robots")
async def list_robots(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="Most robots returned.")] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9, description="Robots skipped first.")] = 0,
) -> list[StoredRobot]:
    """Stored robots, oldest first (the built-in examples come first)."""
    return [stored_robot(e) for e in await in_thread(store.list_robots, limit, offset)]


@router.get("/{robot_id}", response_model=StoredRobot, summary="Read a stored robot")
async def get_robot(robot_id: RobotId, store: StoreDep) -> StoredRobot:
    """The stored robot, or 404."""
    entry = await in_thread(store.get_robot, robot_id)
    if entry is None:
        raise NotFoundError(f"no stored robot with id {robot_id!r}")
    return stored_robot(entry)


@router.get(
    "/{robot_id}/urdf",
    summary="The robot as a URDF",
    response_class=Response,
    responses={200: {"content": {"application/xml": {}}, "description": "A URDF document."}},
)
async def get_robot_urdf(robot_id: RobotId, store: StoreDep) -> Response:
    """A URDF of any stored robot, calibrated ones (``cal-…``) included: for a robot imported
    from a URDF its own document with the model's joint origins written in (all else as it
    was); for a DH robot a generated URDF, one link per joint frame. Both add the frames
    ``observa_measurement`` and ``observa_tcp``: the transform between them is ``/v1/fk``."""
    model = await _stored_model(robot_id, store)
    return Response(await _export(urdf_from_robot, model, robot_id), media_type="application/xml")


@router.get(
    "/{robot_id}/dh.csv",
    summary="The DH table as CSV",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}, "description": "One row per joint."}},
)
async def get_robot_dh_table(robot_id: RobotId, store: StoreDep) -> Response:
    """The DH table of a stored DH-family robot (columns joint, type, theta_deg, d_mm, a_mm,
    alpha_deg, beta_deg, min, max); 422 for a URDF robot."""
    model = await _stored_model(robot_id, store)
    return Response(await _export(dh_table_csv, model, robot_id), media_type="text/csv")
