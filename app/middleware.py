"""ASGI middleware: a request id on every request and response, and, configured from the
settings the lifespan put on ``app.state``, the request body limit (413) and CORS (closed unless
``OBSERVA_CORS_ORIGINS`` is set)."""

from __future__ import annotations

import json
import re
import uuid

from starlette.exceptions import HTTPException
from starlette.middleware.cors import CORSMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.settings import Settings

#: A well-formed incoming ``X-Request-ID`` (kept); anything else is replaced by a fresh id.
REQUEST_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._:-]{0,127}")


class RequestIdMiddleware:
    """Gives every HTTP request an id: the client's ``X-Request-ID`` when well-formed
    (:data:`REQUEST_ID_PATTERN`), else a random hex id. It is put on ``request.state.request_id``
    (the 500 handler reports and logs it) and answered in the ``X-Request-ID`` header."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = next((v for k, v in scope.get("headers", ()) if k == b"x-request-id"), b"")
        text = given.decode("latin-1")
        rid = text if REQUEST_ID_PATTERN.fullmatch(text) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = rid
        header = (b"x-request-id", rid.encode())

        async def send_with_id(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = [h for h in message.get("headers", ()) if h[0].lower() != header[0]]
                message = {**message, "headers": [*headers, header]}
            await send(message)

        await self.app(scope, receive, send_with_id)


def _settings(scope: Scope) -> Settings | None:
    app = scope.get("app")
    state = getattr(app, "state", None)
    return getattr(state, "settings", None)


async def _send_413(send: Send, limit: int) -> None:
    body = json.dumps({"detail": f"request body larger than the limit of {limit} bytes"}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyLimitMiddleware:
    """413 when ``Content-Length`` exceeds the limit, or when the streamed body does."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        settings = _settings(scope)
        if scope["type"] != "http" or settings is None:
            await self.app(scope, receive, send)
            return
        limit = settings.max_body_bytes
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > limit:
                    await _send_413(send, limit)
                    return
        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise HTTPException(413, f"request body larger than the limit of {limit} bytes")
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except HTTPException as exc:  # raised from receive outside a route's handlers
            if exc.status_code != 413 or started:
                raise
            await _send_413(send, limit)


class LazyCORSMiddleware:
    """Starlette's CORS middleware, built on the first request from the settings' origins;
    with no origins configured it adds nothing (no CORS headers: cross-origin use refused)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self._inner: ASGIApp | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if self._inner is None:
            settings = _settings(scope)
            origins = list(settings.cors_origins) if settings is not None else []
            self._inner = (
                CORSMiddleware(
                    self.app,
                    allow_origins=origins,
                    allow_methods=["GET", "POST"],
                    allow_headers=["content-type", "x-api-key", "authorization"],
                )
                if origins
                else self.app
            )
        await self._inner(scope, receive, send)
