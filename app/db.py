"""The store: robots, selections and calibrations in any SQLAlchemy database (SQLite default).

Rows here are persistence only; the API's pydantic schemas (:mod:`app.schemas`) and the engine's
dataclasses (:mod:`core`) are separate. Each stored result is the JSON body the API returned,
with the request that produced it. Every write commits before the call returns.

Every stored row belongs to a workspace (column ``workspace``, default ``"default"``): a
:class:`Store` reads and writes the rows of its :attr:`Store.workspace` only (the built-in
example robots are visible to every workspace); :meth:`Store.scoped` gives the view of another
workspace over the same connection pool (app.access: the workspace of the request's API key).
"""

from __future__ import annotations

import copy
import uuid
from contextvars import ContextVar
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    DateTime,
    LargeBinary,
    String,
    create_engine,
    event,
    inspect,
    or_,
    select,
    text,
)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import IntegrityError, OperationalError, ProgrammingError
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker

#: The workspace of rows stored before workspaces existed, of ``OBSERVA_API_KEY`` and of an
#: open service (no key configured).
DEFAULT_WORKSPACE = "default"
#: The workspace of a store view that belongs to no workspace (app.deps gives it to routes that
#: run without an API key check): it reads no stored result and cannot write one.
NO_WORKSPACE = ""
#: The ``source`` of the built-in example robots, visible to every workspace.
EXAMPLE_SOURCE = "example"


class Base(DeclarativeBase):
    """Declarative base of the store's tables."""


def _workspace_column() -> Mapped[str]:
    return mapped_column(
        String(64), default=DEFAULT_WORKSPACE, server_default=DEFAULT_WORKSPACE, index=True
    )


class RobotRow(Base):
    """A stored robot model (the API's ``Robot`` JSON)."""

    __tablename__ = "robots"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    body: Mapped[dict[str, Any]] = mapped_column(JSON)
    source: Mapped[str] = mapped_column(String(32), default="user")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    workspace: Mapped[str] = _workspace_column()


class SelectionRow(Base):
    """A pose selection: its request and its response body."""

    __tablename__ = "selections"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    result: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    workspace: Mapped[str] = _workspace_column()


class CalibrationRow(Base):
    """A calibration: its request and its response body."""

    __tablename__ = "calibrations"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    result: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    workspace: Mapped[str] = _workspace_column()


class ApiKeyRow(Base):
    """An API key (app.access): a client's workspace and scope, and a keyed hash of its secret
    (never the secret itself)."""

    __tablename__ = "api_keys"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    workspace: Mapped[str] = mapped_column(String(64), index=True)
    scope: Mapped[str] = mapped_column(String(16))
    name: Mapped[str | None] = mapped_column(String(200), nullable=True)
    salt: Mapped[str] = mapped_column(String(64))
    digest: Mapped[str] = mapped_column(String(128))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class JobRow(Base):
    """A heavy request run in the background (app.jobs): the HTTP request to replay, its state
    and its outcome. A queue engine carrying jobs elsewhere needs only ``id`` (the request to
    replay is here)."""

    __tablename__ = "jobs"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    operation: Mapped[str] = mapped_column(String(200))
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), index=True)
    progress: Mapped[dict[str, Any]] = mapped_column(JSON)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    result_url: Mapped[str | None] = mapped_column(String(300), nullable=True)
    error: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    idempotency_key: Mapped[str | None] = mapped_column(String(200), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    # Who submitted it (app.access): the replay acts for this key; never its secret.
    workspace: Mapped[str] = _workspace_column()
    key_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    key_scope: Mapped[str] = mapped_column(String(16), default="admin", server_default="admin")


class IdempotencyRow(Base):
    """The answer to a POST sent with an ``Idempotency-Key`` (app.idempotency)."""

    __tablename__ = "idempotency_keys"
    key: Mapped[str] = mapped_column(String(300), primary_key=True)
    fingerprint: Mapped[str] = mapped_column(String(64))
    status_code: Mapped[int | None] = mapped_column(nullable=True)
    headers: Mapped[list[Any] | None] = mapped_column(JSON, nullable=True)
    body: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    workspace: Mapped[str] = _workspace_column()


_WORKSPACE_DDL = f"VARCHAR(64) NOT NULL DEFAULT '{DEFAULT_WORKSPACE}'"
#: Columns added to tables after they were first created: ``(table, column, SQL type and the
#: value of rows already there)``. Rows stored before workspaces belong to the default one;
#: jobs queued before keys per client act as the service's own admin (they were replayed with
#: ``OBSERVA_API_KEY``). ``create_all`` never alters an existing table, hence
#: :func:`add_missing_columns`.
ADDED_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("robots", "workspace", _WORKSPACE_DDL),
    ("selections", "workspace", _WORKSPACE_DDL),
    ("calibrations", "workspace", _WORKSPACE_DDL),
    ("jobs", "workspace", _WORKSPACE_DDL),
    ("jobs", "key_id", "VARCHAR(32)"),
    ("jobs", "key_scope", "VARCHAR(16) NOT NULL DEFAULT 'admin'"),
    ("idempotency_keys", "workspace", _WORKSPACE_DDL),
)
#: Statements run with a column's addition, for the rows already there: stored idempotency
#: keys get the default workspace in front (app.idempotency.scoped_key), so a retry across the
#: upgrade still gets its stored answer.
_BACKFILL: dict[tuple[str, str], str] = {
    ("idempotency_keys", "workspace"): (
        f'UPDATE idempotency_keys SET "key" = \'{DEFAULT_WORKSPACE} \' || "key"'
    ),
}


def add_missing_columns(engine: Engine) -> list[str]:
    """Add the :data:`ADDED_COLUMNS` a database made by an older version lacks, with their
    indexes and :data:`_BACKFILL`; the ``table.column`` names added."""
    changed: list[str] = []
    for name, column, ddl in ADDED_COLUMNS:
        if column in {c["name"] for c in inspect(engine).get_columns(name)}:
            continue
        try:
            with engine.begin() as connection:
                connection.execute(text(f"ALTER TABLE {name} ADD COLUMN {column} {ddl}"))
                if (name, column) in _BACKFILL:
                    connection.execute(text(_BACKFILL[name, column]))
        except (OperationalError, ProgrammingError):
            # Another process starting on the same database added it first: fine if it is there.
            if column not in {c["name"] for c in inspect(engine).get_columns(name)}:
                raise
            continue
        changed.append(f"{name}.{column}")
        for index in Base.metadata.tables[name].indexes:
            if column in index.columns:
                index.create(engine, checkfirst=True)
    return changed


#: PostgreSQL advisory lock key held while a process creates the store's tables.
DDL_LOCK = 0x0B5E_DB


class ConflictError(ValueError):
    """An id is already taken."""


def new_id() -> str:
    """A fresh random id (32 hex digits)."""
    return uuid.uuid4().hex


#: The id a request replayed as a job gives the resource it creates (the job's id; app.jobs).
RESULT_ID: ContextVar[str | None] = ContextVar("observa_result_id", default=None)


def result_id() -> str:
    """The id of a selection or calibration being created: the job's id when run as a job (so
    a job run twice, after its worker died, stores one resource), else a fresh one."""
    return RESULT_ID.get() or new_id()


def _now() -> datetime:
    return datetime.now(UTC)


def make_engine(url: str) -> Engine:
    """A SQLAlchemy engine for ``url``; for a SQLite file, its directory is created."""
    parsed = make_url(url)
    kwargs: dict[str, Any] = {"pool_pre_ping": True}
    if parsed.get_backend_name() == "sqlite":
        kwargs = {"connect_args": {"check_same_thread": False, "timeout": 30}}
        if parsed.database and parsed.database != ":memory:":
            Path(parsed.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, **kwargs)
    if parsed.get_backend_name() == "sqlite":

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
            cursor = dbapi_connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            # FULL: in WAL mode, NORMAL may lose the last acknowledged commits on power loss.
            cursor.execute("PRAGMA synchronous=FULL")
            cursor.close()

    return engine


class Store:
    """Typed access to the tables; every method opens its own session and commits."""

    def __init__(self, engine: Engine, workspace: str = DEFAULT_WORKSPACE) -> None:
        self.engine = engine
        self.workspace = workspace
        self._sessions = sessionmaker(engine, expire_on_commit=False)

    @classmethod
    def open(cls, url: str) -> Store:
        """Connect to ``url``, create missing tables and add missing columns (on PostgreSQL
        under an advisory lock: replicas starting together never race to create one table)."""
        engine = make_engine(url)
        with engine.begin() as connection:
            if engine.dialect.name == "postgresql":
                connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": DDL_LOCK})
            Base.metadata.create_all(connection)
        add_missing_columns(engine)
        return cls(engine)

    def scoped(self, workspace: str) -> Store:
        """The same store (same connection pool) seen from ``workspace``."""
        if workspace == self.workspace:
            return self
        view = copy.copy(self)
        view.workspace = workspace
        return view

    def close(self) -> None:
        """Release the connection pool."""
        self.engine.dispose()

    def ping(self) -> bool:
        """True when the database answers ``SELECT 1``."""
        with self.engine.connect() as connection:
            return connection.execute(text("SELECT 1")).scalar() == 1

    def _session(self) -> Session:
        return self._sessions()

    def _writer(self) -> str:
        """The workspace rows written now belong to (a view of no workspace writes nothing)."""
        if self.workspace == NO_WORKSPACE:
            raise RuntimeError("this store view belongs to no workspace: it cannot store results")
        return self.workspace

    # ------------------------------------------------------------------ robots
    def put_robot(
        self, body: dict[str, Any], robot_id: str | None = None, source: str = "user"
    ) -> str:
        """Store a robot; raises :class:`ConflictError` if ``robot_id`` is taken."""
        robot_id = robot_id or new_id()
        row = RobotRow(
            id=robot_id,
            name=str(body.get("name", "")),
            body=body,
            source=source,
            created_at=_now(),
            workspace=self._writer(),
        )
        with self._session() as session:
            session.add(row)
            try:
                session.commit()
            except IntegrityError:
                session.rollback()
                raise ConflictError(f"robot id {robot_id!r} already exists") from None
        return robot_id

    def ensure_robot(self, robot_id: str, body: dict[str, Any], source: str) -> None:
        """Store ``body`` under ``robot_id`` unless that id exists already."""
        with self._session() as session:
            if session.get(RobotRow, robot_id) is not None:
                return
        try:
            self.put_robot(body, robot_id, source)
        except ConflictError:  # another process stored it meanwhile: same outcome
            return

    def _visible_robot(self) -> Any:
        """The robots this workspace sees: its own and the built-in examples."""
        return or_(RobotRow.workspace == self.workspace, RobotRow.source == EXAMPLE_SOURCE)

    def get_robot(self, robot_id: str) -> dict[str, Any] | None:
        """``{"id", "source", "created_at", "robot"}``, or None (also when the robot belongs to
        another workspace)."""
        with self._session() as session:
            row = session.scalars(
                select(RobotRow).where(RobotRow.id == robot_id, self._visible_robot())
            ).first()
            return None if row is None else _robot_out(row)

    def list_robots(self, limit: int = 1000, offset: int = 0) -> list[dict[str, Any]]:
        """The robots this workspace sees, oldest first."""
        with self._session() as session:
            rows = session.scalars(
                select(RobotRow)
                .where(self._visible_robot())
                .order_by(RobotRow.created_at, RobotRow.id)
                .offset(offset)
                .limit(limit)
            )
            return [_robot_out(r) for r in rows]

    # ------------------------------------------------------------------ results
    def put_result(
        self, kind: str, result_id: str, request: dict[str, Any], result: dict[str, Any]
    ) -> None:
        """Store a ``"selection"`` or ``"calibration"`` with its request; commits. An id stored
        already keeps its first result (a job run again after its worker died stores once)."""
        table = _RESULT_TABLES[kind]
        with self._session() as session:
            row = table(
                id=result_id,
                request=request,
                result=result,
                created_at=_now(),
                workspace=self._writer(),
            )
            session.add(row)
            try:
                session.commit()
            except IntegrityError:
                session.rollback()
                if session.get(table, result_id) is None:
                    raise

    def _own_row(self, kind: str, result_id: str) -> SelectionRow | CalibrationRow | None:
        """The row of a selection or calibration of this workspace (None for another's): every
        read of a stored result goes through here."""
        with self._session() as session:
            row = session.get(_RESULT_TABLES[kind], result_id)
            return row if row is not None and row.workspace == self.workspace else None

    def get_result(self, kind: str, result_id: str) -> dict[str, Any] | None:
        """The stored response body of a selection or calibration of this workspace, or None."""
        row = self._own_row(kind, result_id)
        return None if row is None else dict(row.result)

    def get_request(self, kind: str, result_id: str) -> dict[str, Any] | None:
        """The stored request body of a selection or calibration of this workspace, or None."""
        row = self._own_row(kind, result_id)
        return None if row is None else dict(row.request)

    def list_results(self, kind: str, limit: int = 100, offset: int = 0) -> list[dict[str, Any]]:
        """``{"id", "created_at"}`` of this workspace's stored results, newest first."""
        table = _RESULT_TABLES[kind]
        with self._session() as session:
            rows = session.execute(
                select(table.id, table.created_at)
                .where(table.workspace == self.workspace)
                .order_by(table.created_at.desc(), table.id)
                .offset(offset)
                .limit(limit)
            )
            return [{"id": i, "created_at": iso_utc(t)} for i, t in rows]


_RESULT_TABLES: dict[str, type[SelectionRow] | type[CalibrationRow]] = {
    "selection": SelectionRow,
    "calibration": CalibrationRow,
}


def iso_utc(moment: datetime | None) -> str | None:
    """A stored moment as ISO 8601 in UTC (None stays None)."""
    if moment is None:
        return None
    if moment.tzinfo is None:  # SQLite drops the zone; values are stored in UTC
        moment = moment.replace(tzinfo=UTC)
    return moment.isoformat()


def _robot_out(row: RobotRow) -> dict[str, Any]:
    return {
        "id": row.id,
        "source": row.source,
        "created_at": iso_utc(row.created_at),
        "robot": dict(row.body),
    }
