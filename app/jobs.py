"""Background jobs: heavy requests answered 202 now and computed later (``Prefer:
respond-async``, RFC 7240; API.md "Jobs").

A job is the HTTP request itself, kept in the store (``jobs`` table: method, path, content type,
body): :class:`JobQueue` replays it through the application, in-process, exactly as a
synchronous call would run (same validation, same engine call, same stored result), and records
the answer: ``done`` with the response body (``result``) and a link to the stored resource
(``result_url``), or ``failed`` with the status code and body of the error. So every heavy route
(selections, calibrations, the CSV upload, routes added later) is a job with no code of its own,
and the queue engine that carries jobs between machines (app.distributed: procrastinate on
PostgreSQL) has only a task ``run_job(job_id)`` that calls :func:`execute` on a worker.

Queued jobs survive a restart: at start, jobs left ``running`` by a process that died are
queued again, and every queued job is resumed, oldest first. ``DELETE /v1/jobs/{id}`` cancels:
a queued job never starts; a running one has its task cancelled, which kills its engine worker
process (app.workers) at once.

A job acts for the API key that submitted it (app.access): its workspace, scope and key id are
stored on the job (never the secret), and the replay carries that principal in the ASGI scope,
so the result lands in the submitter's workspace. A key revoked before its queued job runs is
refused like any revoked key: the job ends ``failed`` with a 401 error, nothing computed or
stored (a running job is not stopped by a revocation: it was let in before).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import logging
import time
from typing import Any, Protocol

from starlette.types import ASGIApp, Message

from app.access import PRINCIPAL_SCOPE_KEY, Principal
from app.db import RESULT_ID
from app.job_store import JobStore
from app.runner import JOB_PROGRESS, EngineRunner, in_thread

logger = logging.getLogger("observa")

#: The scope key marking a request replayed by a job (skips admission, 202 and idempotency).
JOB_SCOPE_KEY = "observa.job"
#: Least seconds between two progress writes of one job.
PROGRESS_WRITE_PERIOD_S = 0.5
#: Operations that store a resource under the job's id (app.db.result_id): its kind and the
#: path it is read at.
STORED_RESOURCES = {
    "selections": ("selection", "/v1/selections"),
    "calibrations": ("calibration", "/v1/calibrations"),
    "calibrations/csv": ("calibration", "/v1/calibrations"),
}


class Executor(Protocol):
    """What :func:`execute` runs a job with (:class:`JobQueue`, app.worker_cli.WorkerRuntime)."""

    app: ASGIApp
    jobs: JobStore
    draining: bool


def job_request(method: str, path: str, content_type: str, body: bytes) -> dict[str, Any]:
    """The stored form of an HTTP request (no credentials: the job records who submitted it,
    and the replay acts for that principal)."""
    return {
        "method": method,
        "path": path,
        "content_type": content_type,
        "body_b64": base64.b64encode(body).decode("ascii"),
    }


def operation_of(path: str) -> str:
    """``/v1/calibrations/csv`` → ``calibrations/csv``."""
    return path.removeprefix("/v1/")


async def replay(
    app: ASGIApp, request: dict[str, Any], principal: Principal, job_id: str
) -> tuple[int, bytes]:
    """Run a stored request through ``app`` for ``principal`` (the key that submitted it: in
    the ASGI scope, no key header; app.deps checks the key is still active); its status code
    and body."""
    body = base64.b64decode(request["body_b64"])
    headers = [
        (b"content-type", str(request["content_type"]).encode("latin-1")),
        (b"content-length", str(len(body)).encode()),
    ]
    path = str(request["path"])
    scope = {
        "type": "http",
        "asgi": {"version": "3.0", "spec_version": "2.3"},
        "http_version": "1.1",
        "method": str(request["method"]),
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "root_path": "",
        "query_string": b"",
        "headers": headers,
        "client": ("job", 0),
        "server": ("job", 0),
        "state": {},
        JOB_SCOPE_KEY: job_id,
        PRINCIPAL_SCOPE_KEY: principal,
    }
    delivered = False
    status = 500
    chunks: list[bytes] = []

    async def receive() -> Message:
        nonlocal delivered
        if not delivered:
            delivered = True
            return {"type": "http.request", "body": body, "more_body": False}
        await asyncio.Event().wait()  # no disconnect: the job ends by cancellation only
        raise AssertionError("unreachable")

    async def send(message: Message) -> None:
        nonlocal status
        if message["type"] == "http.response.start":
            status = int(message["status"])
        elif message["type"] == "http.response.body":
            chunks.append(message.get("body", b""))

    await app(scope, receive, send)
    return status, b"".join(chunks)


def _parsed(body: bytes) -> Any:
    try:
        return json.loads(body)
    except ValueError:
        return body.decode("utf-8", "replace")


class JobQueue:
    """Runs queued jobs of one store, ``concurrency`` at once, in this server process."""

    def __init__(
        self,
        app: ASGIApp,
        jobs: JobStore,
        runner: EngineRunner,
        concurrency: int,
    ) -> None:
        self.app = app
        self.jobs = jobs
        self.runner = runner
        self.concurrency = concurrency
        self._queue: asyncio.Queue[str] = asyncio.Queue()
        self._running: dict[str, asyncio.Task[None]] = {}
        # Jobs this process claimed and has not finished: stop() queues any of them again that
        # a claim or an interrupted requeue left "running" in the store.
        self._claimed: set[str] = set()
        self._consumers: list[asyncio.Task[None]] = []
        self.draining = False

    @property
    def queued(self) -> int:
        """Jobs waiting in this process."""
        return self._queue.qsize()

    @property
    def running(self) -> int:
        """Jobs being computed in this process."""
        return len(self._running)

    async def start(self) -> None:
        """Resume the store's queued jobs and start the consumers."""
        for job_id in await in_thread(self.jobs.recover):
            self._queue.put_nowait(job_id)
        self._consumers = [asyncio.ensure_future(self._consume()) for _ in range(self.concurrency)]

    async def submit(
        self, operation: str, request: dict[str, Any], key: str | None, principal: Principal
    ) -> str:
        """Store a queued job of ``principal`` and queue it here; its id."""
        job_id = await in_thread(self.jobs.create, operation, request, key, principal)
        self._queue.put_nowait(job_id)
        return job_id

    async def cancel(self, job_id: str) -> dict[str, Any] | None:
        """Cancel a job (queued: never starts; running: its engine worker is killed); the job
        afterwards, or None if unknown."""
        status = await in_thread(self.jobs.cancel_queued, job_id)
        task = self._running.get(job_id)
        if status == "running" and task is not None:
            task.cancel()
            await asyncio.wait([task], timeout=5.0)
        return await in_thread(self.jobs.get, job_id)

    async def _consume(self) -> None:
        while not self.draining:
            job_id = await self._queue.get()
            if self.draining:
                return  # stays queued in the store; resumed after the restart
            self._claimed.add(job_id)
            if not await in_thread(self.jobs.claim, job_id):
                self._claimed.discard(job_id)
                continue  # cancelled while queued
            task = asyncio.ensure_future(execute(self, job_id))
            self._running[job_id] = task
            try:
                await asyncio.wait([task])
            finally:
                self._running.pop(job_id, None)
            self._claimed.discard(job_id)

    async def stop(self, grace_s: float) -> None:
        """Stop taking jobs (queued ones stay queued in the store); let running ones finish for
        ``grace_s`` seconds, then cancel them (back to ``queued``: resumed after a restart)."""
        self.draining = True
        running = list(self._running.values())
        for consumer in self._consumers:  # they only wait; cancelling one leaves its job be
            consumer.cancel()
        if running:
            _, late = await asyncio.wait(running, timeout=grace_s)
            for task in late:
                task.cancel()
            if late:
                await asyncio.wait(late, timeout=5.0)
        # A consumer cancelled just after its claim, or a task cancelled inside its requeue,
        # leaves the job "running": queued again here (a no-op on jobs that ended).
        for job_id in list(self._claimed):
            await in_thread(self.jobs.requeue, job_id)


def _result_url(request: dict[str, Any], operation: str, result_id: Any) -> str | None:
    if not isinstance(result_id, str):
        return None
    if operation in STORED_RESOURCES:
        return f"{STORED_RESOURCES[operation][1]}/{result_id}"
    return f"{request['path']}/{result_id}"


async def execute(queue: Executor, job_id: str) -> None:
    """Run one claimed job and record its outcome (see module doc). The resource it stores
    takes the job's id; when an earlier run of the job (on a worker that died before recording
    the outcome) stored it already, the job is done with that stored resource, not run again."""
    jobs = queue.jobs
    request = await in_thread(jobs.request_of, job_id)
    principal = await in_thread(jobs.principal_of, job_id)
    if request is None or principal is None:
        return
    operation = operation_of(str(request["path"]))
    if operation in STORED_RESOURCES:
        store = jobs.store.scoped(principal.workspace)
        stored = await in_thread(store.get_result, STORED_RESOURCES[operation][0], job_id)
        if stored is not None:
            url = _result_url(request, operation, job_id)
            await in_thread(jobs.finish, job_id, "done", result=stored, result_url=url)
            return
    last_write = 0.0
    writing: asyncio.Future[None] | None = None
    latest: dict[str, Any] = {}  # the newest report, written or not: the job ends with it

    def report(**progress: Any) -> None:
        nonlocal last_write, writing, latest
        latest = progress
        now = time.monotonic()
        if now - last_write < PROGRESS_WRITE_PERIOD_S or (writing and not writing.done()):
            return
        last_write = now
        writing = asyncio.ensure_future(in_thread(jobs.set_progress, job_id, progress))

    token = JOB_PROGRESS.set(report)
    id_token = RESULT_ID.set(job_id)
    try:
        status, body = await replay(queue.app, request, principal, job_id)
    except asyncio.CancelledError:
        if queue.draining:
            await asyncio.shield(in_thread(jobs.requeue, job_id))
        else:
            await asyncio.shield(in_thread(jobs.finish, job_id, "cancelled"))
        raise
    except Exception as exc:  # noqa: BLE001 - recorded on the job, logged
        logger.exception("job %s failed", job_id)
        await in_thread(
            jobs.finish, job_id, "failed", error={"status_code": 500, "detail": repr(exc)}
        )
        return
    finally:
        JOB_PROGRESS.reset(token)
        RESULT_ID.reset(id_token)
        if writing is not None:
            with contextlib.suppress(BaseException):
                await asyncio.shield(writing)
    parsed = _parsed(body)
    if 200 <= status < 300:
        result_id = parsed.get("id") if isinstance(parsed, dict) else None
        url = _result_url(request, operation, result_id)
        await in_thread(jobs.finish, job_id, "done", result=parsed, result_url=url, progress=latest)
    elif status == 503 and queue.draining:
        await in_thread(jobs.requeue, job_id)  # refused by a stopping server: resume later
    else:
        error = {"status_code": status, "detail": _detail(parsed)}
        await in_thread(jobs.finish, job_id, "failed", error=error)


def _detail(parsed: Any) -> Any:
    return parsed.get("detail", parsed) if isinstance(parsed, dict) else parsed
