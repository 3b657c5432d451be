"""Request dependencies (``Annotated`` aliases): settings, store, engine runner, API key, and
robot resolution (inline ``robot`` or stored ``robot_id``)."""

from __future__ import annotations

import hmac
from collections.abc import Iterable
from typing import Annotated

from fastapi import Depends, HTTPException, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from app.convert import robot_model
from app.db import Store
from app.errors import NotFoundError
from app.runner import EngineRunner, in_thread
from app.schemas.common import RobotRef
from app.settings import Settings
from core.robot import RobotModel


async def get_app_settings(request: Request) -> Settings:
    """The settings the app was started with. (These getters are ``async``: FastAPI runs a
    plain ``def`` dependency in a thread, a hop per dependency per request under load.)"""
    return request.app.state.settings


async def get_store(request: Request) -> Store:
    """The app's store (opened in the lifespan)."""
    return request.app.state.store


async def get_runner(request: Request) -> EngineRunner:
    """The app's engine runner."""
    return request.app.state.runner


SettingsDep = Annotated[Settings, Depends(get_app_settings)]
StoreDep = Annotated[Store, Depends(get_store)]
RunnerDep = Annotated[EngineRunner, Depends(get_runner)]

_key_header = APIKeyHeader(
    name="X-API-Key", auto_error=False, description="The service's API key, when one is set."
)
_bearer = HTTPBearer(auto_error=False, description="Alternatively: Authorization: Bearer <key>.")


def require_api_key(
    settings: SettingsDep,
    header_key: Annotated[str | None, Security(_key_header)] = None,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)] = None,
) -> None:
    """401 unless the configured API key (if any) is given; constant-time comparison."""
    expected = settings.api_key
    if expected is None:
        return
    given = header_key if header_key is not None else (bearer.credentials if bearer else None)
    if given is None or not hmac.compare_digest(given.encode(), expected.encode()):
        raise HTTPException(
            401,
            "missing or wrong API key: send it in the X-API-Key header",
            headers={"WWW-Authenticate": "Bearer"},
        )


def key_accepted(settings: Settings, headers: Iterable[tuple[bytes, bytes]]) -> bool:
    """True when no key is configured or the raw ASGI ``headers`` carry it (``X-API-Key`` or
    ``Authorization: Bearer``); for middleware that must not act for an unauthorized client."""
    if settings.api_key is None:
        return True
    given: str | None = None
    for name, value in headers:
        if name == b"x-api-key":
            given = value.decode("latin-1")
            break
        if name == b"authorization" and value[:7].lower() == b"bearer ":
            given = value[7:].decode("latin-1").strip()
    return given is not None and hmac.compare_digest(given.encode(), settings.api_key.encode())


async def resolve_robot(ref: RobotRef, store: Store) -> RobotModel:
    """The core model of a request's inline ``robot`` or stored ``robot_id`` (404 if unknown)."""
    if ref.robot is not None:
        return robot_model(ref.robot)
    stored = await in_thread(store.get_robot, ref.robot_id)
    if stored is None:
        raise NotFoundError(f"robot_id: no stored robot with id {ref.robot_id!r}")
    return robot_model(stored["robot"], ("robot_id",))
