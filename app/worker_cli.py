"""``observa worker``: a process that runs the jobs of every API replica (``OBSERVA_QUEUE=
procrastinate``, app.distributed).

It builds the service once (:func:`app.main.create_app`, its lifespan: the store, the engine
worker pool; no HTTP server) and runs a procrastinate worker taking ``OBSERVA_ENGINE_WORKERS``
jobs at once; each job is the stored request replayed through the app (app.jobs.execute), as
the in-process queue does. Beside it, a sweep hands back to the queue the jobs of workers that
stopped sending heartbeats (killed machines) and queues again job rows whose deferral was lost.

SIGTERM/SIGINT: no new job is taken; running ones have ``OBSERVA_SHUTDOWN_GRACE_S`` seconds, then
are stopped and queued again (another worker resumes them).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import socket
from datetime import UTC, datetime, timedelta
from typing import Any

from procrastinate.job_context import AbortReason
from sqlalchemy import select
from starlette.types import ASGIApp

from app.db import JobRow
from app.job_store import JobStore
from app.jobs import execute
from app.runner import in_thread
from app.settings import Settings, SettingsError

logger = logging.getLogger("observa")

#: Seconds a job row may stay ``queued`` with no task before the sweep queues it again.
ORPHAN_AFTER_S = 60.0
#: Fraction of ``OBSERVA_STALLED_AFTER_S`` between two heartbeats (procrastinate's own 10/30).
HEARTBEAT_FRACTION = 1 / 3
#: Seconds between two polls for abort requests (cancellation), besides LISTEN/NOTIFY.
ABORT_POLL_S = 1.0


class WorkerRuntime:
    """What :func:`app.jobs.execute` needs to run a job in this worker process."""

    def __init__(self, app: ASGIApp, jobs: JobStore) -> None:
        self.app = app
        self.jobs = jobs
        self.draining = False
        self.queue_app: Any = None

    async def run(self, job_id: str, attempts: int, abort_reason: Any) -> None:
        """Claim and run job ``job_id``. A retry (``attempts > 0``) may take a row left
        ``running`` by a worker that died."""
        if not await in_thread(self.jobs.claim, job_id, attempts > 0):
            return  # cancelled while queued, or done already
        try:
            await execute(self, job_id)
        except asyncio.CancelledError:
            if abort_reason() == AbortReason.SHUTDOWN:  # the row was queued again: carry it
                from app.distributed import defer

                with contextlib.suppress(Exception):
                    await asyncio.shield(defer(self.queue_app, job_id))
            raise


async def requeue_orphans(queue_app: Any, jobs: JobStore, older_than_s: float) -> int:
    """Defer job rows ``queued`` for ``older_than_s`` seconds (their API process died between
    storing and deferring them); how many were looked at. A row still queued in procrastinate
    is left as it is (queueing lock)."""
    from app.distributed import defer

    before = datetime.now(UTC) - timedelta(seconds=older_than_s)

    def old_rows() -> list[str]:
        with jobs.store._sessions() as session:
            query = select(JobRow.id).where(JobRow.status == "queued", JobRow.created_at < before)
            return list(session.scalars(query.limit(1000)))

    ids = await in_thread(old_rows)
    for job_id in ids:
        await defer(queue_app, job_id)
    return len(ids)


async def sweep(queue_app: Any, jobs: JobStore, stalled_after_s: float) -> None:
    """Forever: retry stalled jobs every ``stalled_after_s / 3`` s, re-defer orphans every
    :data:`ORPHAN_AFTER_S` s."""
    from app.distributed import retry_stalled

    period = max(0.2, stalled_after_s * HEARTBEAT_FRACTION)
    last_orphans = 0.0
    loop = asyncio.get_running_loop()
    while True:
        await asyncio.sleep(period)
        try:
            await retry_stalled(queue_app, jobs, stalled_after_s)
            if loop.time() - last_orphans >= ORPHAN_AFTER_S:
                last_orphans = loop.time()
                await requeue_orphans(queue_app, jobs, ORPHAN_AFTER_S)
        except Exception:  # noqa: BLE001 - the database may be back at the next sweep
            logger.warning("the stalled-job sweep failed", exc_info=True)


async def serve_worker(settings: Settings, name: str) -> None:
    """Run the worker until SIGTERM/SIGINT (see module doc)."""
    from app.distributed import QUEUE_NAME
    from app.main import create_app

    if settings.queue != "procrastinate":
        raise SettingsError("observa worker needs OBSERVA_QUEUE=procrastinate")
    app = create_app(settings)
    async with app.router.lifespan_context(app):
        queue = app.state.jobs
        runtime = WorkerRuntime(app, queue.jobs)
        runtime.queue_app = queue.queue_app
        worker = asyncio.ensure_future(
            queue.queue_app.run_worker_async(
                queues=[QUEUE_NAME],
                name=name,
                concurrency=settings.engine_workers,
                additional_context={"runtime": runtime},
                install_signal_handlers=False,
                update_heartbeat_interval=settings.stalled_after_s * HEARTBEAT_FRACTION,
                stalled_worker_timeout=settings.stalled_after_s,
                abort_job_polling_interval=ABORT_POLL_S,
                shutdown_graceful_timeout=settings.shutdown_grace_s,
            )
        )
        sweeper = asyncio.ensure_future(
            sweep(queue.queue_app, queue.jobs, settings.stalled_after_s)
        )
        loop = asyncio.get_running_loop()

        def stop() -> None:
            grace = settings.shutdown_grace_s
            logger.info("worker %s stopping: running jobs have %.0f s", name, grace)
            runtime.draining = True
            worker.cancel()  # procrastinate stops fetching, waits, then aborts (SHUTDOWN)

        for signum in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(signum, stop)
        logger.info("worker %s: %d jobs at once", name, settings.engine_workers)
        try:
            with contextlib.suppress(asyncio.CancelledError):
                await worker
        finally:
            for signum in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(signum)
            sweeper.cancel()
            with contextlib.suppress(BaseException):
                await sweeper


def run(args: argparse.Namespace) -> int:
    """``observa worker`` (app.cli)."""
    import sys

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    try:
        settings = Settings.from_env()
        asyncio.run(serve_worker(settings, args.name or f"{socket.gethostname()}"))
    except SettingsError as exc:
        print(f"observa worker: {exc}", file=sys.stderr)
        return 2
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``observa worker``."""
    parser.add_argument("--name", default=None, help="worker name in logs (default: host name)")
    parser.add_argument(
        "--log-level",
        default="info",
        choices=["critical", "error", "warning", "info", "debug"],
        help="log level",
    )
