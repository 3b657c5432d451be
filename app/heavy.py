"""The heavy lane's front door: admission (503 when full), ``Prefer: respond-async`` (202 and a
job), and cancellation of a synchronous heavy call whose client went away.

Heavy requests (:data:`HEAVY_PATHS`) are admitted while fewer than ``engine_workers +
OBSERVA_MAX_QUEUED`` are in the service (running, waiting for a worker, or queued as jobs);
beyond that the answer is 503 with ``Retry-After`` *before the body is read*, so a burst costs
no memory. Cheap requests never pass here and never wait behind heavy ones (app.runner lanes).

A synchronous heavy call runs with its body read in full first; then the connection is watched,
and when the client disconnects before the answer, the call is cancelled (its engine worker is
killed: app.workers) and nothing is stored.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import anyio
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.deps import authorized
from app.errors import EngineUnavailableError
from app.jobs import JOB_SCOPE_KEY, JobQueue, job_request, operation_of
from app.middleware import _settings
from app.runner import HeavyLane

#: POST routes that run as heavy work (and may run as jobs). Routes added later join here.
HEAVY_PATHS = frozenset(
    {"/v1/selections", "/v1/calibrations", "/v1/calibrations/csv", "/v1/simulations"}
)
#: Seconds a refused client is asked to wait (``Retry-After``).
RETRY_AFTER_S = 5
_RETRY = [(b"retry-after", str(RETRY_AFTER_S).encode())]


@dataclass
class Admission:
    """Heavy requests in the service now (on ``app.state.admission``); ``gate`` lets at most
    ``engine_workers`` synchronous ones into the application at once, the others wait as
    bytes (not parsed, not validated: no memory or GIL spent on work that cannot run yet)."""

    inflight: int = 0
    gate: HeavyLane | None = None

    def load(self, queue: JobQueue | None) -> int:
        """Synchronous heavy calls plus this process's queued and running jobs."""
        jobs = 0 if queue is None else queue.queued + queue.running
        return self.inflight + jobs


def prefers_async(headers: Any) -> bool:
    """True when a ``Prefer`` header (RFC 7240) carries the ``respond-async`` preference."""
    for name, value in headers:
        if name != b"prefer":
            continue
        for item in value.decode("latin-1").split(","):
            token = item.split(";", 1)[0].split("=", 1)[0].strip().lower()
            if token == "respond-async":
                return True
    return False


def _header(scope: Scope, wanted: bytes) -> str | None:
    for name, value in scope.get("headers", ()):
        if name == wanted:
            return value.decode("latin-1")
    return None


async def send_json(
    send: Send, status: int, body: Any, headers: list[tuple[bytes, bytes]] | None = None
) -> None:
    """A complete JSON response."""
    data = json.dumps(body).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(data)).encode()),
                *(headers or []),
            ],
        }
    )
    await send({"type": "http.response.body", "body": data})


async def read_body(receive: Receive) -> bytes | None:
    """The whole request body, or None when the client disconnected first."""
    chunks: list[bytes] = []
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            return None
        chunks.append(message.get("body", b""))
        if not message.get("more_body", False):
            return b"".join(chunks)


async def run_until_disconnect(
    app: ASGIApp, scope: Scope, body: bytes, receive: Receive, send: Send
) -> None:
    """``app`` on an already-read ``body``; cancelled if the client disconnects first."""
    delivered = False
    answered = False
    gone = anyio.Event()

    async def replay_receive() -> Message:
        nonlocal delivered
        if not delivered:
            delivered = True
            return {"type": "http.request", "body": body, "more_body": False}
        await gone.wait()
        return {"type": "http.disconnect"}

    async def tracking_send(message: Message) -> None:
        nonlocal answered
        if message["type"] == "http.response.body" and not message.get("more_body", False):
            answered = True
        await send(message)

    async with anyio.create_task_group() as group:

        async def watch() -> None:
            while True:
                message = await receive()
                if message["type"] == "http.disconnect":
                    if not answered:
                        gone.set()
                        group.cancel_scope.cancel()  # the engine worker is killed
                    return

        group.start_soon(watch)
        gate = scope["app"].state.admission.gate
        if gate is None:
            await app(scope, replay_receive, tracking_send)
        else:
            try:
                await gate.acquire()
            except EngineUnavailableError as exc:  # the server began stopping meanwhile
                await send_json(send, 503, {"detail": str(exc)}, _RETRY)
                group.cancel_scope.cancel()
                return
            try:
                await app(scope, replay_receive, tracking_send)
            finally:
                gate.release()
        group.cancel_scope.cancel()


class HeavyRequestMiddleware:
    """See the module doc."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        settings = _settings(scope)
        if (
            scope["type"] != "http"
            or scope.get("method") != "POST"
            or scope.get("path") not in HEAVY_PATHS
            or JOB_SCOPE_KEY in scope
            or settings is None
        ):
            await self.app(scope, receive, send)
            return
        principal = await authorized(scope)
        if principal is None:  # 401 or 403 from the application
            await self.app(scope, receive, send)
            return
        state = scope["app"].state
        admission: Admission = state.admission
        queue: JobQueue | None = getattr(state, "jobs", None)
        retry = _RETRY
        if queue is None or queue.draining or state.runner.lane.draining:
            await send_json(send, 503, {"detail": "the service is stopping; retry"}, retry)
            return
        capacity = settings.engine_workers + settings.max_queued
        if admission.load(queue) >= capacity:
            detail = (
                f"the heavy queue is full ({capacity} requests running or queued; "
                "OBSERVA_MAX_QUEUED); retry later"
            )
            await send_json(send, 503, {"detail": detail}, retry)
            return
        if prefers_async(scope.get("headers", ())):
            body = await read_body(receive)
            if body is None:
                return
            path = str(scope["path"])
            request = job_request("POST", path, _header(scope, b"content-type") or "", body)
            key = _header(scope, b"idempotency-key")
            job_id = await queue.submit(operation_of(path), request, key, principal)
            location = f"/v1/jobs/{job_id}"
            await send_json(
                send,
                202,
                {"id": job_id, "status": "queued", "location": location},
                [(b"location", location.encode()), (b"preference-applied", b"respond-async")],
            )
            return
        admission.inflight += 1
        try:
            body = await read_body(receive)
            if body is None:
                return
            await run_until_disconnect(self.app, scope, body, receive, send)
        finally:
            admission.inflight -= 1
