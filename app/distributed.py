"""Jobs carried between machines: API replicas and ``observa worker`` processes over PostgreSQL
(``OBSERVA_QUEUE=procrastinate``), with procrastinate as the queue engine.

Why procrastinate: it keeps its queue in the same PostgreSQL as the store (no second service to
run, back up and secure, unlike Celery or RQ with Redis), it is maintained, asyncio-native (a
job here is an ``async`` replay through the ASGI app), and it has what a killed machine needs:
worker heartbeats, stalled-job detection, and job abortion signalled through the database
(LISTEN/NOTIFY, polled as a fallback).

A job is still the stored HTTP request (app.jobs, table ``jobs``, the API's view of it); the
queue engine carries only its id. An API process stores the job row and defers the task
:data:`TASK_NAME` with that id (queueing lock = the id: a job is queued in procrastinate at most
once); it runs no job itself. A worker (:mod:`app.worker_cli`) fetches the task, claims the row
(``queued`` → ``running``) and replays the request exactly as :class:`app.jobs.JobQueue` does.

A worker killed mid-job stops sending heartbeats; after ``OBSERVA_STALLED_AFTER_S`` seconds any
other worker's sweep (:func:`retry_stalled`) hands the task back to the queue, and its next run
re-claims the row left ``running`` (a retry, ``attempts > 0``). A job's stored resource takes the
job's id (app.db.result_id), and an attempt finding it already stored finishes from it
(app.jobs.execute): a job stores its result once, however often it is run.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

import psycopg
from procrastinate import App, PsycopgConnector
from procrastinate.exceptions import AlreadyEnqueued
from procrastinate.schema import SchemaManager
from sqlalchemy.engine import make_url
from starlette.types import ASGIApp

from app.access import Principal
from app.job_store import JobStore
from app.runner import in_thread
from app.settings import Settings, SettingsError

logger = logging.getLogger("observa")

#: The procrastinate task that runs one stored job.
TASK_NAME = "observa.run_job"
#: The procrastinate queue of the jobs.
QUEUE_NAME = "observa"
#: Seconds between two reads of the queue depth by an API process (admission, /readyz).
DEPTH_PERIOD_S = 1.0
#: Seconds a cancelled running job is waited for before DELETE answers.
CANCEL_WAIT_S = 5.0
#: Seconds between two looks at a cancelled job's row while waiting.
CANCEL_POLL_S = 0.1
#: Advisory lock key serializing the schema creation of processes starting together.
SCHEMA_LOCK = 0x0B5E_4A


def libpq_url(database_url: str) -> str:
    """The libpq URL of a SQLAlchemy PostgreSQL URL (``postgresql+psycopg://`` → ``postgresql://``)."""
    url = make_url(database_url)
    if url.get_backend_name() != "postgresql":
        raise SettingsError(
            "OBSERVA_QUEUE=procrastinate needs a PostgreSQL store: set OBSERVA_DATABASE_URL to "
            f"postgresql+psycopg://... (got the {url.get_backend_name()!r} backend)"
        )
    return url.set(drivername="postgresql").render_as_string(hide_password=False)


def check_settings(settings: Settings) -> None:
    """Raise :class:`SettingsError` when the queue setting cannot work with this store."""
    if settings.queue == "procrastinate":
        libpq_url(settings.database_url)


def apply_schema(database_url: str) -> None:
    """Create procrastinate's tables if absent (once, whichever process starts first)."""
    with psycopg.connect(libpq_url(database_url), autocommit=True) as connection:
        with connection.transaction():
            connection.execute("SELECT pg_advisory_xact_lock(%s)", (SCHEMA_LOCK,))
            present = connection.execute(
                "SELECT to_regclass('procrastinate_jobs') IS NOT NULL"
            ).fetchone()
            if not (present and present[0]):
                connection.execute(SchemaManager.get_schema())


def make_procrastinate(database_url: str) -> App:
    """A procrastinate app on the store's database, with the job task registered."""
    connector = PsycopgConnector(conninfo=libpq_url(database_url), min_size=1, max_size=8)
    queue_app = App(connector=connector)
    queue_app.task(name=TASK_NAME, queue=QUEUE_NAME, pass_context=True)(run_job_task)
    return queue_app


async def run_job_task(context: Any, job_id: str) -> None:
    """The task: run the stored job ``job_id`` on this worker (app.worker_cli sets the runtime
    in the worker's context)."""
    runtime = context.additional_context["runtime"]
    await runtime.run(job_id, attempts=context.job.attempts, abort_reason=context.abort_reason)


class ProcrastinateQueue:
    """The job queue of an API process in distributed mode: stores jobs and defers them to the
    workers; counts, cancels. Same interface as :class:`app.jobs.JobQueue`."""

    def __init__(self, app: ASGIApp, jobs: JobStore, settings: Settings) -> None:
        self.app = app
        self.jobs = jobs
        self.settings = settings
        self.queue_app = make_procrastinate(settings.database_url)
        self.draining = False
        self._queued = 0
        self._running = 0
        self._depth_task: asyncio.Task[None] | None = None

    @property
    def queued(self) -> int:
        """Jobs waiting in the database (read at most :data:`DEPTH_PERIOD_S` ago)."""
        return self._queued

    @property
    def running(self) -> int:
        """Jobs being computed in this process: none (they run on the workers). Admission
        (app.heavy) so bounds the jobs waiting in the database, whatever the workers run."""
        return 0

    @property
    def running_anywhere(self) -> int:
        """Jobs being computed by any worker (read at most :data:`DEPTH_PERIOD_S` ago)."""
        return self._running

    async def start(self) -> None:
        """Create procrastinate's schema if needed, open its pool, start the depth reader."""
        await in_thread(apply_schema, self.settings.database_url)
        await self.queue_app.open_async()
        await self.refresh()
        self._depth_task = asyncio.ensure_future(self._read_depth())

    async def refresh(self) -> None:
        """Read the queue depth from the database now."""
        self._queued = await in_thread(self.jobs.count, "queued")
        self._running = await in_thread(self.jobs.count, "running")

    async def _read_depth(self) -> None:
        while True:
            await asyncio.sleep(DEPTH_PERIOD_S)
            try:
                await self.refresh()
            except Exception:  # noqa: BLE001 - /readyz reports the store; keep reading
                logger.warning("could not read the job queue's depth", exc_info=True)

    async def submit(
        self, operation: str, request: dict[str, Any], key: str | None, principal: Principal
    ) -> str:
        """Store a queued job of ``principal`` and hand it to the workers; its id."""
        job_id = await in_thread(self.jobs.create, operation, request, key, principal)
        try:
            await defer(self.queue_app, job_id)
        except BaseException:
            error = {"status_code": 503, "detail": "the job could not be queued"}
            await asyncio.shield(in_thread(self.jobs.finish, job_id, "failed", error=error))
            raise
        self._queued += 1
        return job_id

    async def cancel(self, job_id: str) -> dict[str, Any] | None:
        """Cancel a job: a queued one never starts; a running one, on whichever worker, has its
        task aborted (its engine process is killed) within about a second."""
        status = await in_thread(self.jobs.cancel_queued, job_id)
        if status in ("cancelled", "running"):
            manager = self.queue_app.job_manager
            for job in await manager.list_jobs_async(queueing_lock=job_id):
                if job.id is not None:  # a finished one is left as it is
                    await manager.cancel_job_by_id_async(job.id, abort=True)
        if status == "running":
            deadline = asyncio.get_running_loop().time() + CANCEL_WAIT_S
            while asyncio.get_running_loop().time() < deadline:
                job = await in_thread(self.jobs.get, job_id)
                if job is None or job["status"] != "running":
                    return job
                await asyncio.sleep(CANCEL_POLL_S)
        return await in_thread(self.jobs.get, job_id)

    async def stop(self, grace_s: float) -> None:
        """Stop deferring (nothing runs here: the workers keep the queued jobs)."""
        self.draining = True
        if self._depth_task is not None:
            self._depth_task.cancel()
            with contextlib.suppress(BaseException):
                await self._depth_task
        await self.queue_app.close_async()


async def defer(queue_app: App, job_id: str) -> None:
    """Queue task :data:`TASK_NAME` for ``job_id`` (a job already waiting is left as it is)."""
    task = queue_app.tasks[TASK_NAME]
    with contextlib.suppress(AlreadyEnqueued):
        await task.configure(queueing_lock=job_id).defer_async(job_id=job_id)


async def retry_stalled(queue_app: App, jobs: JobStore, stalled_after_s: float) -> int:
    """Hand back to the queue the tasks of workers silent for ``stalled_after_s`` seconds (killed,
    or cut off); how many. Any worker may run this at any time: a task already handed back by
    another one is skipped. A stalled job cancelled meanwhile (``DELETE``) is not run again:
    procrastinate fails its task, and its row is recorded ``cancelled``."""
    manager = queue_app.job_manager
    count = 0
    for job in await manager.get_stalled_jobs(
        queue=QUEUE_NAME, task_name=TASK_NAME, seconds_since_heartbeat=stalled_after_s
    ):
        job_id = str(job.task_kwargs.get("job_id"))
        try:
            await manager.retry_job(job)
        except Exception:  # noqa: BLE001 - retried by another worker first
            continue
        assert job.id is not None  # a stored job
        if (await manager.get_job_status_async(job.id)).value == "failed":  # abort requested
            await in_thread(jobs.finish, job_id, "cancelled")
            continue
        logger.warning("job %s: its worker stopped; queued again", job_id)
        count += 1
    return count
