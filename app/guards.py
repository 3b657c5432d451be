"""ASGI middleware against hostile or broken clients: content types (415), security headers on
every response (CSP and framing rules on HTML), and a time limit on reading a request body.

* A JSON route refuses any other content type with 415: ``text/plain`` and form encodings are
  what a browser sends cross-site without a CORS preflight ("simple requests"), so accepting
  them would let any web page write to an open server. The CSV upload is the one route that
  takes ``multipart/form-data`` (and only that).
* Every response says ``X-Content-Type-Options: nosniff``; HTML responses also carry a
  ``Content-Security-Policy`` (nothing loaded from elsewhere, ``frame-ancestors 'none'``),
  ``X-Frame-Options: DENY`` and ``Referrer-Policy: no-referrer``.
* A request body must arrive within ``OBSERVA_BODY_TIMEOUT_S`` seconds of its headers (408
  otherwise), so a client that sends a body slowly cannot hold a connection and a task forever.
  (Half-sent *headers* are cut by ``observa serve``'s protocol: app.serve.)
"""

from __future__ import annotations

import base64
import hashlib
import json
from functools import lru_cache

import anyio
from starlette.exceptions import HTTPException
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.middleware import _settings

#: The one route whose body is a multipart form (the CSV upload).
MULTIPART_PATHS = frozenset({"/v1/calibrations/csv"})
#: Methods whose body a route reads.
BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})

#: Swagger UI (``/docs``): its own scripts and styles (and the inline start-up script).
DOCS_POLICY = (
    "default-src 'none'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self'; base-uri 'none'; form-action 'none'; "
    "frame-ancestors 'none'"
)


@lru_cache(maxsize=1)
def report_policy() -> str:
    """The policy of other HTML (the calibration report): inline styles, data: images, and
    only the report's own script, allowed by its hash."""
    from app.report import _SCRIPT

    digest = base64.b64encode(hashlib.sha256(_SCRIPT.encode()).digest()).decode()
    return (
        f"default-src 'none'; script-src 'sha256-{digest}'; style-src 'unsafe-inline'; "
        "img-src data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    )


def _media_type(scope: Scope) -> str | None:
    for name, value in scope.get("headers", ()):
        if name == b"content-type":
            return value.decode("latin-1").split(";", 1)[0].strip().lower()
    return None


def _is_json(media: str | None) -> bool:
    return media is not None and (media == "application/json" or media.endswith("+json"))


def _routed(scope: Scope) -> bool:
    """True when some route serves this method at this path (else 404/405 say why)."""
    app = scope.get("app")
    router = getattr(app, "router", None)
    if router is None:
        return False
    return any(route.matches(scope)[0] == Match.FULL for route in router.routes)


async def _send_json(send: Send, status: int, body: dict, extra: list | None = None) -> None:
    data = json.dumps(body).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(data)).encode()),
        *(extra or []),
    ]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": data})


class ContentTypeMiddleware:
    """415 unless a routed request with a body says ``application/json`` (``*/*+json``), or
    ``multipart/form-data`` on :data:`MULTIPART_PATHS`."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (
            scope["type"] != "http"
            or scope.get("method") not in BODY_METHODS
            or not scope.get("path", "").startswith("/v1/")
            or not _routed(scope)
        ):
            await self.app(scope, receive, send)
            return
        media = _media_type(scope)
        if scope["path"] in MULTIPART_PATHS:
            ok, wanted = media == "multipart/form-data", "multipart/form-data"
        else:
            ok, wanted = _is_json(media), "application/json"
        if ok:
            await self.app(scope, receive, send)
            return
        await _send_json(
            send,
            415,
            {"detail": f"unsupported content type {media or '(none)'}: send {wanted}"},
            [(b"accept", wanted.encode())],
        )


class SecurityHeadersMiddleware:
    """``nosniff`` on every response; CSP, ``X-Frame-Options`` and ``Referrer-Policy`` on HTML."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope.get("path", "")

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", ()))
                names = {k.lower() for k, _ in headers}
                extra = [(b"x-content-type-options", b"nosniff")]
                media = next((v for k, v in headers if k.lower() == b"content-type"), b"")
                if media.lower().startswith(b"text/html"):
                    policy = DOCS_POLICY if path.startswith("/docs") else report_policy()
                    extra += [
                        (b"content-security-policy", policy.encode()),
                        (b"x-frame-options", b"DENY"),
                        (b"referrer-policy", b"no-referrer"),
                    ]
                headers += [(k, v) for k, v in extra if k not in names]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)


class BodyTimeoutMiddleware:
    """408 when the request body has not fully arrived ``body_timeout_s`` after the headers."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        settings = _settings(scope)
        if scope["type"] != "http" or settings is None or scope.get("method") not in BODY_METHODS:
            await self.app(scope, receive, send)
            return
        deadline = anyio.current_time() + settings.body_timeout_s
        done = False
        started = False

        async def timed_receive() -> Message:
            nonlocal done
            if done:
                return await receive()
            with anyio.move_on_after(max(deadline - anyio.current_time(), 0.0)) as scope_:
                message = await receive()
            if scope_.cancelled_caught:
                raise HTTPException(408, _late(settings.body_timeout_s))
            if message["type"] != "http.request" or not message.get("more_body", False):
                done = True
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, timed_receive, tracking_send)
        except HTTPException as exc:  # raised from receive outside a route's handlers
            if exc.status_code != 408 or started:
                raise
            await _send_json(
                send, 408, {"detail": _late(settings.body_timeout_s)}, [(b"connection", b"close")]
            )


def _late(limit_s: float) -> str:
    return f"the request body did not arrive within {limit_s:g} s of its headers"
