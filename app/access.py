"""Access: API keys per client, each of one workspace and one scope, stored hashed.

A key's token is ``obs_<id>_<secret>``: ``id`` (16 hex digits) names the stored row and is not
secret; ``secret`` is 32 random bytes from :mod:`secrets` (256 bits, URL-safe base64). The store
keeps ``HMAC-SHA256(salt, secret)`` with a random 16-byte salt per key, never the token.

Why a fast keyed hash and not scrypt/PBKDF2: a slow key-derivation function exists to make
guessing a *low-entropy* secret (a password) expensive. A 256-bit random secret cannot be
guessed whatever the hash costs (2^256 candidates), so stretching adds no security; it would add
tens of milliseconds of CPU to every request, and let unauthenticated clients burn the CPU of a
2-core cell controller by sending wrong keys. HMAC-SHA256 is preimage-resistant, the per-key
salt makes equal secrets (never expected) hash differently, and the stored digest is compared
with :func:`hmac.compare_digest` (constant time).

Scopes are ordered: ``read`` (GET) < ``write`` (also POST, DELETE) < ``admin`` (everything).
``OBSERVA_API_KEY`` is an admin key of the default workspace. With no ``OBSERVA_API_KEY`` and no
key ever created in the store, the service is open (admin of the default workspace); once a key
has been created the service stays closed, also after every key is revoked.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
import weakref
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal, cast, get_args

from sqlalchemy import CursorResult, select, update

from app.db import DEFAULT_WORKSPACE, ApiKeyRow, Store, iso_utc

KeyScope = Literal["read", "write", "admin"]
#: The scopes, weakest first: a key may do what its scope and every weaker one may.
SCOPES: tuple[KeyScope, ...] = get_args(KeyScope)
#: The weakest scope each HTTP method needs (any other method: admin).
METHOD_SCOPES: dict[str, KeyScope] = {
    "GET": "read",
    "HEAD": "read",
    "OPTIONS": "read",
    "POST": "write",
    "PUT": "write",
    "PATCH": "write",
    "DELETE": "write",
}
#: Prefix of every token this module issues.
TOKEN_PREFIX = "obs_"
#: Hex digits of a key id.
KEY_ID_LENGTH = 16
#: Random bytes of a token's secret.
SECRET_BYTES = 32
#: Random bytes of a key's salt.
SALT_BYTES = 16
#: A workspace name.
WORKSPACE_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
#: The ASGI scope key of a principal set by trusted in-process code (a job replaying a stored
#: request for the workspace it was submitted in); never settable by an HTTP client.
PRINCIPAL_SCOPE_KEY = "observa.principal"

_TOKEN = re.compile(rf"{TOKEN_PREFIX}([0-9a-f]{{{KEY_ID_LENGTH}}})_([A-Za-z0-9_-]{{20,100}})")


class AccessError(ValueError):
    """A key operation with a bad argument (an unknown scope, a malformed workspace name)."""


@dataclass(frozen=True)
class Principal:
    """Who a request acts for: a workspace and a scope; ``key_id`` is the stored key's id,
    ``"env"`` for ``OBSERVA_API_KEY``, None for an open service."""

    workspace: str
    scope: KeyScope
    key_id: str | None = None

    def allows(self, needed: KeyScope) -> bool:
        """True when this principal's scope is ``needed`` or stronger."""
        return SCOPES.index(self.scope) >= SCOPES.index(needed)


#: The principal of an open service, and of ``OBSERVA_API_KEY``.
OPEN = Principal(DEFAULT_WORKSPACE, "admin", None)
ENV_ADMIN = Principal(DEFAULT_WORKSPACE, "admin", "env")


def needed_scope(method: str) -> KeyScope:
    """The weakest scope an HTTP ``method`` needs."""
    return METHOD_SCOPES.get(method.upper(), "admin")


def digest(salt: bytes, secret: str) -> str:
    """``HMAC-SHA256(salt, secret)`` in hex: what the store keeps of a token (module doc)."""
    return hmac.new(salt, secret.encode(), hashlib.sha256).hexdigest()


def check_workspace(workspace: str) -> str:
    """``workspace`` when it is a valid name (:data:`WORKSPACE_PATTERN`), else AccessError."""
    if not WORKSPACE_PATTERN.fullmatch(workspace):
        raise AccessError(
            f"workspace: {workspace!r} is not a name of 1-64 letters, digits, '.', '_' or '-'"
            " starting with a letter or digit"
        )
    return workspace


def _key_out(row: ApiKeyRow) -> dict[str, Any]:
    return {
        "id": row.id,
        "workspace": row.workspace,
        "scope": row.scope,
        "name": row.name,
        "created_at": iso_utc(row.created_at),
        "revoked_at": iso_utc(row.revoked_at),
    }


class KeyStore:
    """The API keys of a :class:`app.db.Store` (table ``api_keys``)."""

    def __init__(self, store: Store) -> None:
        self._sessions = store._sessions

    def create(self, workspace: str, scope: str, name: str | None = None) -> tuple[str, str]:
        """A new key; ``(id, token)``. The token is returned only here: it is not stored."""
        check_workspace(workspace)
        if scope not in SCOPES:
            raise AccessError(f"scope: expected one of {', '.join(SCOPES)}, got {scope!r}")
        key_id = secrets.token_hex(KEY_ID_LENGTH // 2)
        secret = secrets.token_urlsafe(SECRET_BYTES)
        salt = secrets.token_bytes(SALT_BYTES)
        row = ApiKeyRow(
            id=key_id,
            workspace=workspace,
            scope=scope,
            name=name,
            salt=salt.hex(),
            digest=digest(salt, secret),
            created_at=datetime.now(UTC),
        )
        with self._sessions() as session:
            session.add(row)
            session.commit()
        return key_id, f"{TOKEN_PREFIX}{key_id}_{secret}"

    def list(self, workspace: str | None = None) -> list[dict[str, Any]]:
        """Every key (revoked ones too) or those of ``workspace``, oldest first; never a secret
        or a digest."""
        query = select(ApiKeyRow).order_by(ApiKeyRow.created_at, ApiKeyRow.id)
        if workspace is not None:
            query = query.where(ApiKeyRow.workspace == workspace)
        with self._sessions() as session:
            return [_key_out(r) for r in session.scalars(query)]

    def revoke(self, key_id: str) -> bool:
        """Revoke a key (its token gets 401 from then on); False when no such key is active."""
        with self._sessions() as session:
            done = cast(
                "CursorResult[Any]",
                session.execute(
                    update(ApiKeyRow)
                    .where(ApiKeyRow.id == key_id, ApiKeyRow.revoked_at.is_(None))
                    .values(revoked_at=datetime.now(UTC))
                ),
            )
            session.commit()
            return bool(done.rowcount)

    def any(self) -> bool:
        """True when a key was ever created (then the service is never open)."""
        with self._sessions() as session:
            return session.scalars(select(ApiKeyRow.id).limit(1)).first() is not None

    def active(self, key_id: str) -> Principal | None:
        """The principal of the key ``key_id`` while it is not revoked, else None."""
        with self._sessions() as session:
            row = session.get(ApiKeyRow, key_id)
        if row is None or row.revoked_at is not None or row.scope not in SCOPES:
            return None
        return Principal(row.workspace, row.scope, row.id)

    def verify(self, token: str) -> Principal | None:
        """The principal of an active key's ``token``, or None (unknown, wrong or revoked)."""
        match = _TOKEN.fullmatch(token)
        if match is None:
            return None
        key_id, secret = match.groups()
        with self._sessions() as session:
            row = session.get(ApiKeyRow, key_id)
        if row is None:
            digest(b"\0" * SALT_BYTES, secret)  # the same work as for a known id
            return None
        if not hmac.compare_digest(digest(bytes.fromhex(row.salt), secret), row.digest):
            return None
        if row.revoked_at is not None or row.scope not in SCOPES:
            return None
        return Principal(row.workspace, row.scope, row.id)


def from_env_key(env_key: str | None, token: str | None) -> Principal | None:
    """:data:`ENV_ADMIN` when ``token`` is ``OBSERVA_API_KEY`` (constant-time), else None; no
    I/O, so the event loop can call it."""
    if env_key is None or token is None:
        return None
    return ENV_ADMIN if hmac.compare_digest(token.encode(), env_key.encode()) else None


def authenticate_stored(store: Store, env_key: str | None, token: str | None) -> Principal | None:
    """Who ``token`` acts for when it is not ``OBSERVA_API_KEY``: a stored active key → its
    workspace and scope; an open service (no ``env_key``, no key ever stored) → :data:`OPEN`
    whatever the token; else None (401). Reads the store: call it off the event loop."""
    if token is not None:
        principal = KeyStore(store).verify(token)
        if principal is not None:
            return principal
    if env_key is None and not _keys_exist(store):
        return OPEN
    return None


def authenticate(store: Store, env_key: str | None, token: str | None) -> Principal | None:
    """Who ``token`` acts for (module doc): :func:`from_env_key`, else
    :func:`authenticate_stored`."""
    return from_env_key(env_key, token) or authenticate_stored(store, env_key, token)


def reverify(store: Store, principal: Principal) -> Principal | None:
    """``principal`` (recorded when a job was submitted) if it may still act now, else None: a
    stored key while it is not revoked (its row's workspace and scope), so a job whose key was
    revoked before it ran is refused (401) instead of acting for a client no longer trusted.
    ``OBSERVA_API_KEY`` and an open service's principal (also every job queued before keys per
    client existed) act as recorded: the admin of the default workspace, the service's own.
    Reads the store: call it off the event loop."""
    if principal.key_id is None or principal.key_id == ENV_ADMIN.key_id:
        return principal
    return KeyStore(store).active(principal.key_id)


def token_of_headers(headers: Iterable[tuple[bytes, bytes]]) -> str | None:
    """The key in raw ASGI ``headers``: ``X-API-Key``, else ``Authorization: Bearer``."""
    bearer = None
    for name, value in headers:
        if name == b"x-api-key":
            return value.decode("latin-1")
        if name == b"authorization" and value[:7].lower() == b"bearer ":
            bearer = value[7:].decode("latin-1").strip()
    return bearer


#: Engines of stores where a key has been created: keys are never deleted (only revoked), so
#: once closed a store stays closed and the check needs no query any more.
_CLOSED: weakref.WeakSet[Any] = weakref.WeakSet()


def _keys_exist(store: Store) -> bool:
    if store.engine in _CLOSED:
        return True
    if KeyStore(store).any():
        _CLOSED.add(store.engine)
        return True
    return False
