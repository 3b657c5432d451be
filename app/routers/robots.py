"""``/v1/robots``: stored robot models, reusable by ``robot_id``."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from app.convert import robot_model
from app.deps import StoreDep
from app.errors import NotFoundError
from app.runner import in_thread
from app.schemas.common import Problem, Robot
from app.schemas.robots import RobotCreate, StoredRobot

router = APIRouter(prefix="/v1/robots", tags=["robots"])

RobotId = Annotated[str, Path(max_length=64, description="A stored robot's id, e.g. 'seed'.")]


def stored_robot(entry: dict) -> StoredRobot:
    """The API shape of a store entry."""
    return StoredRobot(
        id=entry["id"], source=entry["source"], created_at=entry["created_at"], **entry["robot"]
    )


@router.post(
    "",
    response_model=StoredRobot,
    summary="Store a robot model",
    responses={409: {"model": Problem, "description": "The given id is taken."}},
)
async def create_robot(body: RobotCreate, store: StoreDep) -> StoredRobot:
    """Validate and store a robot; 409 if the given ``id`` is taken."""
    data = Robot.model_validate(body.model_dump(exclude={"id"})).model_dump(exclude_none=True)
    model = robot_model(data)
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
