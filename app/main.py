"""The ASGI application ``app.main:app``.

Configured from environment variables only (:mod:`app.settings`); the store is opened, its tables
created and the built-in example robots stored (ids ``seed``, ``puma560``, ``ur10``) in the
lifespan, never at import. Tests call :func:`create_app` with explicit :class:`Settings`.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI

from app import errors
from app.db import Store
from app.deps import require_api_key
from app.metrics import Metrics, MetricsMiddleware
from app.middleware import BodyLimitMiddleware, LazyCORSMiddleware
from app.responses import FiniteJSONResponse
from app.routers import (
    calibrations,
    candidates,
    compensation,
    fk,
    health,
    observability,
    robots,
    selections,
)
from app.runner import EngineRunner, in_thread
from app.schemas.common import V1_ERRORS
from app.settings import Settings, get_settings

logger = logging.getLogger("observa")

DESCRIPTION = """
Where to measure a robot for calibration, and the calibration itself.

Units everywhere: **mm** and **degrees**. Every request that takes `robot` (an inline model) also
takes `robot_id` of a stored one; the seed paper's robot is stored as `seed`.
Errors: 422 with the field path and a sentence, 404 unknown ids, 413 over the body limit,
401 without the API key (when `OBSERVA_API_KEY` is set).
"""


def seed_store(store: Store) -> None:
    """Store the built-in example robots (nominal models) under their names, if absent."""
    from core.robot import example_names, load_example

    for name in example_names():
        store.ensure_robot(name, load_example(name).to_dict(), "example")


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service. ``settings`` default to :func:`get_settings` (read in the lifespan)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        active = settings if settings is not None else get_settings()
        store = await in_thread(Store.open, active.database_url)
        await in_thread(seed_store, store)
        app.state.settings = active
        app.state.store = store
        runner = EngineRunner(
            active.engine_workers, app.state.metrics, processes=active.engine_processes
        )
        runner.start()
        app.state.runner = runner
        try:
            yield
        finally:
            runner.close()
            store.close()

    app = FastAPI(
        title="Observa",
        version="0.1.0",
        summary="Observability-optimal measurement poses and robot calibration.",
        description=DESCRIPTION,
        lifespan=lifespan,
        default_response_class=FiniteJSONResponse,
    )
    app.state.metrics = Metrics()
    errors.install(app)
    protected = [Depends(require_api_key)]
    app.include_router(health.router)
    for module in (robots, fk, observability, candidates, selections, calibrations, compensation):
        app.include_router(module.router, dependencies=protected, responses=V1_ERRORS)
    # Outermost last: metrics see every response (including 413s), CORS answers preflights.
    app.add_middleware(BodyLimitMiddleware)
    app.add_middleware(LazyCORSMiddleware)
    app.add_middleware(MetricsMiddleware, metrics=app.state.metrics)
    return app


app = create_app()
