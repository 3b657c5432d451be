"""The ASGI application ``app.main:app``.

Configured from environment variables only (:mod:`app.settings`); the store is opened, its tables
created and the built-in example robots stored (ids ``seed``, ``puma560``, ``ur10``) in the
lifespan, never at import. Tests call :func:`create_app` with explicit :class:`Settings`.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import threading
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import Depends, FastAPI
from fastapi.routing import APIRoute

from app import errors
from app.body import docs_router
from app.db import Store
from app.deps import require_api_key
from app.docs import install_offline_docs
from app.guards import BodyTimeoutMiddleware, ContentTypeMiddleware, SecurityHeadersMiddleware
from app.heavy import Admission, HeavyRequestMiddleware
from app.idempotency import IdempotencyMiddleware
from app.job_store import JobStore
from app.jobs import JobQueue
from app.metrics import Metrics, MetricsMiddleware
from app.middleware import BodyLimitMiddleware, LazyCORSMiddleware, RequestIdMiddleware
from app.openapi_extra import document_service_responses
from app.responses import FiniteJSONResponse
from app.routers import (
    calibrations,
    candidates,
    compensation,
    fk,
    health,
    iso9283,
    jobs,
    keys,
    observability,
    robots,
    selections,
    simulations,
)
from app.runner import EngineRunner, HeavyLane, in_thread
from app.schemas.common import V1_ERRORS
from app.settings import Settings, get_settings
from app.version import __version__

logger = logging.getLogger("observa")

DESCRIPTION = """
Where to measure a robot for calibration, and the calibration itself.

Units everywhere: **mm** and **degrees**. Every request that takes `robot` (an inline model) also
takes `robot_id` of a stored one; the seed paper's robot is stored as `seed`.
Errors: 422 with the field path and a sentence, 404 unknown ids, 413 over the body limit,
401 without a valid API key (when `OBSERVA_API_KEY` is set or keys were made with
`observa keys create`), 403 when the key's scope is too weak (read: GET; write: also POST and
DELETE; admin: everything); 500 is a defect of the service and carries a `request_id` (also in
the `X-Request-ID` header of every response) to quote.

Access: every stored result (robots, selections, calibrations, jobs) belongs to the workspace
of the key that made it, and is a 404 for keys of other workspaces; the built-in example robots
are visible to all. `OBSERVA_API_KEY` is an admin key of the workspace `default`.
"""


#: Multiple of the longest request after which a pending idempotency key is forgotten at start
#: by a replica (OBSERVA_QUEUE=procrastinate).
PENDING_KEY_FACTOR = 2.0


def longest_request_s(settings: Settings) -> float:
    """Seconds a request may hold an idempotency key at most: its body's arrival, the engine's
    time limit (a selection's ordering has as long again), and the shutdown grace."""
    return settings.body_timeout_s + 2 * settings.max_time_limit_s + settings.shutdown_grace_s


def seed_store(store: Store) -> None:
    """Store the built-in example robots (nominal models) under their names, if absent."""
    from core.robot import example_names, load_example

    for name in example_names():
        store.ensure_robot(name, load_example(name).to_dict(), "example")


#: Operation ids where the route function's name alone does not say what the operation does,
#: keyed by method and path (the API's contract, so renaming a function cannot change them).
OPERATION_IDS: dict[tuple[str, str], str] = {
    ("POST", "/v1/fk"): "forward_kinematics",
    ("POST", "/v1/observability"): "evaluate_observability",
    ("POST", "/v1/candidates"): "generate_candidates",
    ("POST", "/v1/compensation"): "compensate",
    ("GET", "/v1/calibrations/{calibration_id}/report"): "get_calibration_report",
}


def operation_id(route: APIRoute) -> str:
    """The OpenAPI ``operationId`` of ``route``: its function's name (``create_selection``,
    ``get_calibration``), or :data:`OPERATION_IDS`' entry; a client generator's method name."""
    for method in sorted(route.methods):
        if (method, route.path_format) in OPERATION_IDS:
            return OPERATION_IDS[(method, route.path_format)]
    return route.name


_RESOURCES = (
    robots,
    fk,
    observability,
    candidates,
    selections,
    simulations,
    calibrations,
    compensation,
    iso9283,
    jobs,
    keys,
)


class ObservaAPI(FastAPI):
    """FastAPI whose OpenAPI document comes from a twin app with the routes as declared
    (bodies validated off the event loop are documented as ordinary bodies; app.body)."""

    docs_app: FastAPI | None = None

    def openapi(self) -> dict[str, Any]:
        """The OpenAPI document (cached)."""
        if self.docs_app is None:
            return super().openapi()
        if not self.openapi_schema:
            self.openapi_schema = document_service_responses(self.docs_app.openapi())
        return self.openapi_schema


def _include_routes(app: FastAPI, for_docs: bool) -> None:
    protected = [Depends(require_api_key)]
    app.include_router(health.router)
    for module in _RESOURCES:
        router = docs_router(module.router) if for_docs else module.router
        app.include_router(router, dependencies=protected, responses=V1_ERRORS)


def _chain_signals(callback: Callable[[], None]) -> Callable[[], None]:
    """Call ``callback`` on SIGTERM and SIGINT before the handlers already installed (uvicorn's,
    which stop accepting and drain connections); a function restoring those handlers. Only in
    the main thread (elsewhere, e.g. under a test client, nothing is installed)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: Any) -> None:
        callback()
        old = previous.get(signum)
        if callable(old):
            old(signum, frame)

    for signum in (signal.SIGTERM, signal.SIGINT):
        previous[signum] = signal.getsignal(signum)
        signal.signal(signum, handler)

    def restore() -> None:
        for signum, old in previous.items():
            if signal.getsignal(signum) is handler:
                signal.signal(signum, old)

    return restore


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service. ``settings`` default to :func:`get_settings` (read in the lifespan)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        active = settings if settings is not None else get_settings()
        if active.queue == "procrastinate":  # jobs on `observa worker` processes
            from app.distributed import check_settings

            check_settings(active)  # a clear error before anything starts
        store = await in_thread(Store.open, active.database_url)
        await in_thread(seed_store, store)
        app.state.settings = active
        app.state.store = store
        job_store = JobStore(store)
        # Other replicas may be answering keys of their own: only keys older than any request.
        pending_s = None
        if active.queue != "local":
            pending_s = PENDING_KEY_FACTOR * longest_request_s(active)
        await in_thread(job_store.forget_pending_keys, pending_s)
        runner = EngineRunner(
            active.engine_workers, app.state.metrics, processes=active.engine_processes
        )
        runner.start()
        app.state.runner = runner
        app.state.admission.gate = HeavyLane(active.engine_workers)
        queue: Any
        if active.queue == "procrastinate":
            from app.distributed import ProcrastinateQueue

            queue = ProcrastinateQueue(app, job_store, active)
        else:
            queue = JobQueue(app, job_store, runner, active.engine_workers)
        app.state.jobs = queue
        await queue.start()
        stopping: list[asyncio.Future[None]] = []

        def begin_shutdown() -> None:
            """SIGTERM: refuse new and queued heavy work, let running work finish within the
            grace period, then stop it (jobs go back to queued: resumed after a restart)."""
            if stopping:
                return
            logger.info("stopping: heavy work has %.0f s to finish", active.shutdown_grace_s)
            runner.drain()
            app.state.admission.gate.drain()
            stopping.append(asyncio.ensure_future(queue.stop(active.shutdown_grace_s)))
            loop.call_later(active.shutdown_grace_s, runner.kill_running)

        loop = asyncio.get_running_loop()
        restore = _chain_signals(lambda: loop.call_soon_threadsafe(begin_shutdown))
        try:
            yield
        finally:
            restore()
            if not stopping:
                runner.drain()
                stopping.append(asyncio.ensure_future(queue.stop(0.0)))
            await stopping[0]
            runner.close()
            store.close()

    metadata: dict[str, Any] = {
        "title": "Observa",
        "version": __version__,
        "summary": "Observability-optimal measurement poses and robot calibration.",
        "description": DESCRIPTION,
        "default_response_class": FiniteJSONResponse,
        "generate_unique_id_function": operation_id,
    }
    # /docs from the bundled Swagger UI, not a CDN: a cell controller is often offline.
    app = ObservaAPI(lifespan=lifespan, docs_url=None, redoc_url=None, **metadata)
    install_offline_docs(app)
    docs = FastAPI(**metadata)
    _include_routes(docs, for_docs=True)
    app.docs_app = docs
    app.state.metrics = Metrics()
    app.state.admission = Admission()
    errors.install(app)
    _include_routes(app, for_docs=False)
    # Outermost last: metrics see every response (including 413s), CORS answers preflights.
    # Heavy admission, then idempotency (a retried 202 names the same job), then 415, the
    # body's size and time limits, and security headers on everything.
    app.add_middleware(HeavyRequestMiddleware)
    app.add_middleware(IdempotencyMiddleware)
    app.add_middleware(ContentTypeMiddleware)
    app.add_middleware(BodyLimitMiddleware)
    app.add_middleware(BodyTimeoutMiddleware)
    app.add_middleware(SecurityHeadersMiddleware)
    app.add_middleware(LazyCORSMiddleware)
    app.add_middleware(MetricsMiddleware, metrics=app.state.metrics)
    app.add_middleware(RequestIdMiddleware)  # outermost: every answer carries the id
    return app


app = create_app()
