"""Jobs and idempotency keys in the store (tables ``jobs`` and ``idempotency_keys``, app.db).

Every state change is one committed transaction; the change from ``queued`` to ``running`` is a
conditional UPDATE (``WHERE status = 'queued'``), so two dispatchers (two server processes, or a
queue engine's workers later) never both start one job.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any, Literal, cast

from sqlalchemy import delete, func, select, update
from sqlalchemy.exc import IntegrityError

from app.access import KeyScope, Principal
from app.db import IdempotencyRow, JobRow, Store, iso_utc, new_id

JobStatus = Literal["queued", "running", "done", "failed", "cancelled"]
#: Statuses after which a job never changes again.
FINAL_STATUSES = frozenset({"done", "failed", "cancelled"})


def _now() -> datetime:
    return datetime.now(UTC)


def job_out(row: JobRow) -> dict[str, Any]:
    """The API's view of a job row (app.schemas.jobs.Job)."""
    return {
        "id": row.id,
        "operation": row.operation,
        "status": row.status,
        "progress": dict(row.progress or {}),
        "result": row.result,
        "result_url": row.result_url,
        "error": row.error,
        "created_at": iso_utc(row.created_at),
        "started_at": iso_utc(row.started_at),
        "finished_at": iso_utc(row.finished_at),
    }


class JobStore:
    """Typed access to the jobs and idempotency tables of a :class:`app.db.Store`."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._sessions = store._sessions

    # ------------------------------------------------------------------ jobs
    def create(
        self,
        operation: str,
        request: dict[str, Any],
        idempotency_key: str | None,
        principal: Principal,
    ) -> str:
        """A new queued job submitted by ``principal``; its id."""
        job_id = new_id()
        row = JobRow(
            id=job_id,
            operation=operation,
            request=request,
            status="queued",
            progress={"phase": "queued", "fraction": 0.0},
            idempotency_key=idempotency_key,
            created_at=_now(),
            workspace=principal.workspace,
            key_id=principal.key_id,
            key_scope=principal.scope,
        )
        with self._sessions() as session:
            session.add(row)
            session.commit()
        return job_id

    def get(self, job_id: str, workspace: str | None = None) -> dict[str, Any] | None:
        """The job (API view) or None; also None when it belongs to another ``workspace`` than
        the one given."""
        with self._sessions() as session:
            row = session.get(JobRow, job_id)
            if row is None or (workspace is not None and row.workspace != workspace):
                return None
            return job_out(row)

    def principal_of(self, job_id: str) -> Principal | None:
        """Who submitted a job (its replay acts for them)."""
        with self._sessions() as session:
            row = session.get(JobRow, job_id)
            if row is None:
                return None
            return Principal(row.workspace, cast("KeyScope", row.key_scope), row.key_id)

    def request_of(self, job_id: str) -> dict[str, Any] | None:
        """The stored HTTP request of a job."""
        with self._sessions() as session:
            row = session.get(JobRow, job_id)
            return None if row is None else dict(row.request)

    def claim(self, job_id: str, again: bool = False) -> bool:
        """``queued`` → ``running``; False when the job is not queued (cancelled, taken).
        ``again``: also take a job left ``running`` (by a worker that died; app.distributed)."""
        taken = ("queued", "running") if again else ("queued",)
        with self._sessions() as session:
            changed = session.execute(
                update(JobRow)
                .where(JobRow.id == job_id, JobRow.status.in_(taken))
                .values(
                    status="running",
                    started_at=_now(),
                    progress={"phase": "started", "fraction": 0.0},
                )
            ).rowcount
            session.commit()
        return bool(changed)

    def set_progress(self, job_id: str, progress: dict[str, Any]) -> None:
        """Replace a running job's progress."""
        with self._sessions() as session:
            session.execute(
                update(JobRow)
                .where(JobRow.id == job_id, JobRow.status == "running")
                .values(progress=progress)
            )
            session.commit()

    def finish(
        self,
        job_id: str,
        status: JobStatus,
        result: dict[str, Any] | None = None,
        result_url: str | None = None,
        error: dict[str, Any] | None = None,
        progress: dict[str, Any] | None = None,
    ) -> None:
        """Record the outcome of a job that has not already ended; ``progress``, the job's
        newest report (reports are written at most every 0.5 s), is kept on it."""
        fraction = 1.0 if status == "done" else None
        with self._sessions() as session:
            row = session.get(JobRow, job_id)
            if row is None or row.status in FINAL_STATUSES:
                return
            row.status = status
            row.result = result
            row.result_url = result_url
            row.error = error
            row.progress = {
                **(row.progress or {}),
                **(progress or {}),
                "phase": status,
                "fraction": fraction,
            }
            row.finished_at = _now()
            session.commit()

    def cancel_queued(self, job_id: str) -> str | None:
        """Cancel a queued job; the job's status afterwards (None if unknown)."""
        with self._sessions() as session:
            session.execute(
                update(JobRow)
                .where(JobRow.id == job_id, JobRow.status == "queued")
                .values(status="cancelled", finished_at=_now(), progress={"phase": "cancelled"})
            )
            session.commit()
            row = session.get(JobRow, job_id)
            return None if row is None else row.status

    def requeue(self, job_id: str) -> None:
        """A running job interrupted by a shutdown goes back to ``queued`` (resumed later)."""
        with self._sessions() as session:
            session.execute(
                update(JobRow)
                .where(JobRow.id == job_id, JobRow.status == "running")
                .values(status="queued", started_at=None, progress={"phase": "queued"})
            )
            session.commit()

    def recover(self) -> list[str]:
        """At start: jobs left ``running`` by a process that died are queued again; the ids of
        every queued job, oldest first (one server process per store: multi-process
        dispatching is a queue engine's work)."""
        with self._sessions() as session:
            session.execute(
                update(JobRow)
                .where(JobRow.status == "running")
                .values(status="queued", started_at=None, progress={"phase": "queued"})
            )
            session.commit()
            ids = session.scalars(
                select(JobRow.id)
                .where(JobRow.status == "queued")
                .order_by(JobRow.created_at, JobRow.id)
            )
            return list(ids)

    def count(self, status: JobStatus) -> int:
        """Jobs in ``status``."""
        with self._sessions() as session:
            return int(session.scalar(select(func.count()).where(JobRow.status == status)) or 0)

    # ------------------------------------------------------------------ idempotency keys
    def begin_key(
        self, key: str, fingerprint: str, workspace: str
    ) -> tuple[Literal["new", "replay", "mismatch", "pending"], IdempotencyRow | None]:
        """Reserve ``key`` for a request with ``fingerprint``, or say why not: ``replay`` (the
        stored answer of the same request), ``mismatch`` (another request used the key),
        ``pending`` (the same request is still being answered)."""
        with self._sessions() as session:
            reserved = IdempotencyRow(
                key=key, fingerprint=fingerprint, created_at=_now(), workspace=workspace
            )
            session.add(reserved)
            try:
                session.commit()
                return "new", None
            except IntegrityError:
                session.rollback()
            row = session.get(IdempotencyRow, key)
        if row is None:  # forgotten meanwhile: try once more
            return self.begin_key(key, fingerprint, workspace)
        if row.fingerprint != fingerprint:
            return "mismatch", row
        if row.status_code is None:
            return "pending", row
        return "replay", row

    def complete_key(
        self, key: str, status_code: int, headers: list[list[str]], body: bytes
    ) -> None:
        """Store the answer given to the request that reserved ``key``."""
        with self._sessions() as session:
            session.execute(
                update(IdempotencyRow)
                .where(IdempotencyRow.key == key)
                .values(status_code=status_code, headers=headers, body=body)
            )
            session.commit()

    def forget_key(self, key: str) -> None:
        """Release a key whose request got no storable answer (a retry runs it again)."""
        with self._sessions() as session:
            session.execute(delete(IdempotencyRow).where(IdempotencyRow.key == key))
            session.commit()

    def forget_pending_keys(self, older_than_s: float | None = None) -> None:
        """At start: keys reserved by requests that a dead process never answered (with
        ``older_than_s``: only those reserved that long ago; other replicas may be answering
        the younger ones)."""
        where = [IdempotencyRow.status_code.is_(None)]
        if older_than_s is not None:
            where.append(IdempotencyRow.created_at < _now() - timedelta(seconds=older_than_s))
        with self._sessions() as session:
            session.execute(delete(IdempotencyRow).where(*where))
            session.commit()
