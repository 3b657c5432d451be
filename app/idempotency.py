"""``Idempotency-Key`` on POSTs (draft-ietf-httpapi-idempotency-key-header): a client that
retries a POST after a lost answer gets the stored answer of the first attempt (the same id;
no second calibration or selection), with ``Idempotent-Replayed: true``.

The key is scoped by workspace (app.access: the same key sent by two workspaces names two
independent requests) and by path, and bound to a fingerprint (SHA-256 of the content type and
body): the same key with a different request is refused with **422** (the draft's choice for a
reused key), and a retry while the first attempt is still being answered gets **409** with
``Retry-After``. Answers below 500 are stored (deterministic outcomes, 4xx included); after a
5xx, a 503 or a cancelled request, the key is released so that a retry runs again.
"""

from __future__ import annotations

import hashlib

import anyio
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.deps import authorized
from app.heavy import read_body, send_json
from app.job_store import JobStore
from app.jobs import JOB_SCOPE_KEY
from app.middleware import _settings
from app.runner import in_thread

HEADER = b"idempotency-key"
#: Longest accepted key (characters).
MAX_KEY_LENGTH = 200
#: Response headers never replayed (they belong to each answer).
_FRESH_HEADERS = frozenset({b"x-request-id", b"date", b"server", b"content-length"})


def scoped_key(workspace: str, path: str, key: str) -> str:
    """The stored form of a client's ``key``: per workspace (the same key sent by two
    workspaces names two requests) and per path. Workspace names hold no space and paths start
    with ``/``, so two different triples never give the same string."""
    return f"{workspace} {path} {key}"


def _problem(field: str, msg: str) -> dict:
    return {"detail": [{"loc": ["header", field], "msg": msg, "type": "value_error"}]}


class IdempotencyMiddleware:
    """See the module doc."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        settings = _settings(scope)
        key = None
        if scope["type"] == "http" and scope.get("method") == "POST" and JOB_SCOPE_KEY not in scope:
            key = next((v for k, v in scope.get("headers", ()) if k == HEADER), None)
        principal = None if key is None or settings is None else await authorized(scope)
        if key is None or principal is None:  # no key, or a 401 or 403 from the application
            await self.app(scope, receive, send)
            return
        text = key.decode("latin-1")
        if not text or len(text) > MAX_KEY_LENGTH:
            await send_json(
                send,
                422,
                _problem("Idempotency-Key", f"expected 1 to {MAX_KEY_LENGTH} characters"),
            )
            return
        body = await read_body(receive)
        if body is None:
            return
        media = next((v for k, v in scope.get("headers", ()) if k == b"content-type"), b"")
        fingerprint = hashlib.sha256(media + b"\n" + body).hexdigest()
        jobs = JobStore(scope["app"].state.store)
        stored_key = scoped_key(principal.workspace, str(scope["path"]), text)
        outcome, row = await in_thread(jobs.begin_key, stored_key, fingerprint, principal.workspace)
        if outcome == "mismatch":
            msg = "this Idempotency-Key was used with a different request; use a new key"
            await send_json(send, 422, _problem("Idempotency-Key", msg))
            return
        if outcome == "pending":
            await send_json(
                send,
                409,
                {"detail": "a request with this Idempotency-Key is still being answered"},
                [(b"retry-after", b"1")],
            )
            return
        if outcome == "replay" and row is not None:
            headers = [(k.encode("latin-1"), v.encode("latin-1")) for k, v in row.headers or []]
            data = row.body or b""
            headers += [
                (b"content-length", str(len(data)).encode()),
                (b"idempotent-replayed", b"true"),
            ]
            start = {"type": "http.response.start", "status": row.status_code, "headers": headers}
            await send(start)
            await send({"type": "http.response.body", "body": data})
            return
        await self._first(scope, body, receive, send, jobs, stored_key)

    async def _first(
        self, scope: Scope, body: bytes, receive: Receive, send: Send, jobs: JobStore, key: str
    ) -> None:
        status = 500
        headers: list[list[str]] = []
        chunks: list[bytes] = []
        delivered = False

        async def replay_receive() -> Message:
            nonlocal delivered
            if not delivered:
                delivered = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        async def capture(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
                headers.extend(
                    [k.decode("latin-1"), v.decode("latin-1")]
                    for k, v in message.get("headers", ())
                    if k.lower() not in _FRESH_HEADERS
                )
            elif message["type"] == "http.response.body":
                chunks.append(message.get("body", b""))
            await send(message)

        stored = False
        try:
            await self.app(scope, replay_receive, capture)
            if status < 500:
                await in_thread(jobs.complete_key, key, status, headers, b"".join(chunks))
                stored = True
        finally:
            if not stored:
                with anyio.CancelScope(shield=True):  # also when the client went away
                    await in_thread(jobs.forget_key, key)
