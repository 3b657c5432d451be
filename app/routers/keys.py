"""``/v1/keys``: the API keys of the caller's workspace, for its admin keys (app.access).

The first key is made with ``observa keys create`` (or ``OBSERVA_API_KEY``): an open service has
no admin to make one over HTTP. A stored admin key sees and revokes the keys of its own
workspace only (another workspace's key is a 404, like its results)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Path, Request

from app.access import ENV_ADMIN, AccessError, KeyStore, Principal
from app.errors import InputError, NotFoundError
from app.runner import in_thread
from app.schemas.common import Problem
from app.schemas.keys import ApiKey, CreatedKey, KeyCreate

router = APIRouter(prefix="/v1/keys", tags=["keys"])

KeyId = Annotated[str, Path(max_length=32, description="A key's id (from the list).")]
_ADMIN_ONLY: dict[int | str, dict[str, Any]] = {
    403: {"model": Problem, "description": "Not an admin key (or an open service)."}
}


def admin(request: Request) -> Principal:
    """The caller, when it is an admin key (stored, or ``OBSERVA_API_KEY``); else 403."""
    principal: Principal = request.state.principal  # recorded by app.deps.require_api_key
    if principal.scope != "admin" or principal.key_id is None:
        raise HTTPException(
            403, "managing keys needs an admin key (on an open service: observa keys create)"
        )
    return principal


AdminDep = Annotated[Principal, Depends(admin)]


def _store(request: Request) -> KeyStore:
    return KeyStore(request.app.state.store)


@router.get("", response_model=list[ApiKey], summary="List keys", responses=_ADMIN_ONLY)
async def list_keys(request: Request, caller: AdminDep) -> list[dict[str, Any]]:
    """The keys of the caller's workspace (revoked ones too), oldest first."""
    return await in_thread(_store(request).list, caller.workspace)


@router.post("", response_model=CreatedKey, summary="Make a key", responses=_ADMIN_ONLY)
async def create_key(body: KeyCreate, request: Request, caller: AdminDep) -> dict[str, Any]:
    """A new key; its token is in this answer only."""
    workspace = body.workspace or caller.workspace
    if workspace != caller.workspace and caller != ENV_ADMIN:
        raise HTTPException(403, "a workspace's admin key makes keys of its own workspace only")
    store = _store(request)
    try:
        key_id, token = await in_thread(store.create, workspace, body.scope, body.name)
    except AccessError as exc:
        raise InputError(("body", "workspace"), str(exc)) from None
    key = next(k for k in await in_thread(store.list, workspace) if k["id"] == key_id)
    return {**key, "token": token}


@router.delete("/{key_id}", response_model=ApiKey, summary="Revoke a key", responses=_ADMIN_ONLY)
async def revoke_key(key_id: KeyId, request: Request, caller: AdminDep) -> dict[str, Any]:
    """Revoke a key of the caller's workspace (its token gets 401 from now on); the key."""
    store = _store(request)
    if key_id not in {k["id"] for k in await in_thread(store.list, caller.workspace)}:
        raise NotFoundError(f"no key with id {key_id!r} in this workspace")
    await in_thread(store.revoke, key_id)
    return next(k for k in await in_thread(store.list, caller.workspace) if k["id"] == key_id)
