"""Request dependencies (``Annotated`` aliases): settings, store (seen from the workspace of the
request's API key), engine runner, API key and scope, and robot resolution (inline ``robot`` or
stored ``robot_id``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from starlette.types import Scope

from app.access import (
    PRINCIPAL_SCOPE_KEY,
    Principal,
    authenticate_stored,
    from_env_key,
    needed_scope,
    reverify,
    token_of_headers,
)
from app.convert import robot_model
from app.db import NO_WORKSPACE, Store
from app.errors import NotFoundError
from app.jobs import JOB_SCOPE_KEY
from app.runner import EngineRunner, in_thread
from app.schemas.common import RobotRef
from app.settings import Settings
from core.robot import RobotModel


def get_app_settings(request: Request) -> Settings:
    """The settings the app was started with."""
    return request.app.state.settings


def get_store(request: Request) -> Store:
    """The app's store (opened in the lifespan), seen from the workspace of the request's key
    (:func:`require_api_key`, a dependency of every ``/v1`` router, runs first and records it).
    Without a recorded principal (``/readyz``) the view belongs to no workspace: it reads no
    stored result and writes none (fails closed)."""
    store: Store = request.app.state.store
    principal = getattr(request.state, "principal", None)
    return store.scoped(NO_WORKSPACE if principal is None else principal.workspace)


def get_runner(request: Request) -> EngineRunner:
    """The app's engine runner."""
    return request.app.state.runner


SettingsDep = Annotated[Settings, Depends(get_app_settings)]
StoreDep = Annotated[Store, Depends(get_store)]
RunnerDep = Annotated[EngineRunner, Depends(get_runner)]

_key_header = APIKeyHeader(
    name="X-API-Key",
    auto_error=False,
    description="An API key: OBSERVA_API_KEY, or one made by 'observa keys create'.",
)
_bearer = HTTPBearer(auto_error=False, description="Alternatively: Authorization: Bearer <key>.")


async def authenticate_scope(scope: Scope) -> Principal | None:
    """Who a raw ASGI request acts for (app.access), or None (its answer will be 401): the
    principal already recorded on ``scope`` (by an earlier middleware, or by a job replaying
    its submitter's request), else the request's key checked against ``OBSERVA_API_KEY`` and
    the stored keys, and recorded on ``scope``. For middleware that must not act for an
    unauthorized client, and for :func:`require_api_key`."""
    principal = scope.get(PRINCIPAL_SCOPE_KEY)
    if isinstance(principal, Principal):
        return principal
    app = scope["app"]
    settings: Settings = app.state.settings
    token = token_of_headers(scope.get("headers", ()))
    principal = from_env_key(settings.api_key, token)
    if principal is None:
        principal = await in_thread(authenticate_stored, app.state.store, settings.api_key, token)
    if principal is not None:
        scope[PRINCIPAL_SCOPE_KEY] = principal
    return principal


async def authorized(scope: Scope) -> Principal | None:
    """The request's principal when it may use the request's method (:func:`needed_scope`),
    else None (the application answers 401 or 403)."""
    principal = await authenticate_scope(scope)
    if principal is None or not principal.allows(needed_scope(str(scope.get("method", "")))):
        return None
    return principal


async def require_api_key(
    request: Request,
    settings: SettingsDep,
    header_key: Annotated[str | None, Security(_key_header)] = None,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)] = None,
) -> Principal:
    """The request's principal (app.access): 401 unless the key (if any is required) is
    ``OBSERVA_API_KEY`` or an active stored key; 403 when its scope is too weak for the method.
    A job's replayed request acts for the key that submitted it, if that key would still be let
    in now (a key revoked meanwhile: 401, and the job fails). Recorded on
    ``request.state.principal`` for :func:`get_store`. (``header_key`` and ``bearer`` declare
    the two ways to send a key in the OpenAPI document; :func:`authenticate_scope` reads them.)"""
    del header_key, bearer
    principal: Principal | None
    if JOB_SCOPE_KEY in request.scope:
        submitter = request.scope.get(PRINCIPAL_SCOPE_KEY)
        store: Store = request.app.state.store
        principal = (
            await in_thread(reverify, store, submitter)
            if isinstance(submitter, Principal)
            else None
        )
    else:
        principal = await authenticate_scope(request.scope)
    if principal is None:
        raise HTTPException(
            401,
            "missing, wrong or revoked API key: send it in the X-API-Key header",
            headers={"WWW-Authenticate": "Bearer"},
        )
    needed = needed_scope(request.method)
    if not principal.allows(needed):
        raise HTTPException(
            403, f"this API key's scope is {principal.scope!r}; {request.method} needs {needed!r}"
        )
    request.state.principal = principal
    return principal


async def resolve_robot(ref: RobotRef, store: Store, field: str = "robot_id") -> RobotModel:
    """The core model of a request's inline ``robot`` or stored ``robot_id`` (404 naming
    ``field`` if unknown, or stored by another workspace)."""
    if ref.robot is not None:
        return robot_model(ref.robot)
    stored = await in_thread(store.get_robot, ref.robot_id)
    if stored is None:
        raise NotFoundError(f"{field}: no stored robot with id {ref.robot_id!r}")
    return robot_model(stored["robot"], (field,))
