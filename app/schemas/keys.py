"""``/v1/keys``: API keys of the caller's workspace (app.access), managed by its admin keys."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.access import KeyScope
from app.schemas.common import with_example


class KeyCreate(BaseModel):
    """A key to make. ``workspace`` may name another workspace only with ``OBSERVA_API_KEY``;
    a stored admin key makes keys of its own workspace (the default)."""

    model_config = with_example(lambda: {"scope": "write", "name": "cell 3 PLC"})

    scope: KeyScope = Field(description="'read' (GET), 'write' (also POST, DELETE) or 'admin'.")
    name: str | None = Field(None, max_length=200, description="Whose key it is (a note).")
    workspace: str | None = Field(
        None,
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$",
        description="The key's workspace; default the caller's.",
    )


class ApiKey(BaseModel):
    """A stored key (never its token)."""

    id: str = Field(description="The key's id (the part of the token after 'obs_').")
    workspace: str = Field(description="The workspace its results belong to.")
    scope: KeyScope = Field(description="What it may do.")
    name: str | None = Field(description="A note.")
    created_at: str = Field(description="ISO 8601, UTC.")
    revoked_at: str | None = Field(description="ISO 8601, UTC; null while active.")


class CreatedKey(ApiKey):
    """A new key with its token, shown only in this answer (the store keeps a hash)."""

    token: str = Field(description="Send it as 'X-API-Key: <token>'.")
