"""Service settings, read from environment variables only (``OBSERVA_*``).

Nothing is read at import: :func:`get_settings` builds the settings on first call and caches
them; tests build :class:`Settings` directly and hand them to :func:`app.main.create_app`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path


class SettingsError(ValueError):
    """An ``OBSERVA_*`` environment variable has a value that cannot be used."""


def default_database_url(env: Mapping[str, str]) -> str:
    """SQLite file ``$XDG_DATA_HOME/observa/observa.db`` (``~/.local/share/observa/observa.db``)."""
    base = env.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return f"sqlite:///{Path(base) / 'observa' / 'observa.db'}"


def _int(env: Mapping[str, str], name: str, default: int, minimum: int = 1) -> int:
    raw = env.get(name)
    if raw is None or raw.strip() == "":
        return default
    try:
        value = int(raw)
    except ValueError:
        raise SettingsError(f"{name}: expected an integer, got {raw!r}") from None
    if value < minimum:
        raise SettingsError(f"{name}: expected an integer >= {minimum}, got {value}")
    return value


def _float(env: Mapping[str, str], name: str, default: float) -> float:
    raw = env.get(name)
    if raw is None or raw.strip() == "":
        return default
    try:
        value = float(raw)
    except ValueError:
        raise SettingsError(f"{name}: expected a number, got {raw!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise SettingsError(f"{name}: expected a positive number, got {raw!r}")
    return value


def _bool(env: Mapping[str, str], name: str, default: bool) -> bool:
    raw = env.get(name)
    if raw is None or raw.strip() == "":
        return default
    value = raw.strip().lower()
    if value in ("1", "true", "yes", "on"):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    raise SettingsError(f"{name}: expected 1/0 (true/false), got {raw!r}")


#: Values of ``OBSERVA_QUEUE``.
QUEUES = ("local", "procrastinate")


def _choice(env: Mapping[str, str], name: str, choices: tuple[str, ...], default: str) -> str:
    raw = (env.get(name) or "").strip().lower()
    if raw == "":
        return default
    if raw not in choices:
        raise SettingsError(f"{name}: expected one of {', '.join(choices)}, got {raw!r}")
    return raw


@dataclass(frozen=True)
class Settings:
    """The service's configuration.

    Attributes
    ----------
    database_url : SQLAlchemy URL of the store (``OBSERVA_DATABASE_URL``); default a SQLite file
        under ``$XDG_DATA_HOME/observa/``.
    api_key : when set (``OBSERVA_API_KEY``), every ``/v1`` call needs it in ``X-API-Key``
        (or ``Authorization: Bearer <key>``), or a key made by ``observa keys create``; it is
        an admin key of the workspace ``default`` (app.access).
    max_body_bytes : largest accepted request body, bytes (``OBSERVA_MAX_BODY_BYTES``).
    max_candidates : most poses/candidates/measurements in one request
        (``OBSERVA_MAX_CANDIDATES``).
    max_time_limit_s : upper bound and default of a selection's ``time_limit_s``, seconds
        (``OBSERVA_MAX_TIME_LIMIT_S``).
    engine_workers : engine calls running at once, each in its own worker; more wait
        (``OBSERVA_ENGINE_WORKERS``; default 2).
    engine_processes : run the engine in worker processes (``OBSERVA_ENGINE_PROCESSES=1``, the
        default: the event loop stays responsive) or in threads of the server process (``0``).
    cors_origins : origins allowed by CORS, comma-separated (``OBSERVA_CORS_ORIGINS``); empty
        (the default) sends no CORS headers, so browsers on other origins are refused.
    max_queued : heavy requests (selections, calibrations, jobs) waiting beyond the running
        ones; more are refused with 503 and ``Retry-After`` (``OBSERVA_MAX_QUEUED``).
    shutdown_grace_s : on SIGTERM, seconds running heavy work may finish before it is stopped
        (``OBSERVA_SHUTDOWN_GRACE_S``).
    body_timeout_s : seconds a request body may take to arrive after its headers; later: 408
        (``OBSERVA_BODY_TIMEOUT_S``).
    header_timeout_s : ``observa serve``: seconds a connection may take to send a request's
        headers before it is closed (``OBSERVA_HEADER_TIMEOUT_S``).
    keep_alive_s : ``observa serve``: idle seconds before a keep-alive connection is closed
        (``OBSERVA_KEEP_ALIVE_S``).
    max_connections : ``observa serve``: connections (and requests) at once; more get 503
        (``OBSERVA_MAX_CONNECTIONS``).
    queue : who runs jobs (``OBSERVA_QUEUE``): ``local`` (the default: each server process, in
        process) or ``procrastinate`` (``observa worker`` processes on any machine, over the
        PostgreSQL store; app.distributed).
    stalled_after_s : ``procrastinate``: seconds without a worker's heartbeat after which its
        jobs are run by another worker (``OBSERVA_STALLED_AFTER_S``).
    """

    database_url: str
    api_key: str | None = None
    max_body_bytes: int = 16 * 1024 * 1024
    max_candidates: int = 20_000
    max_time_limit_s: float = 120.0
    engine_workers: int = 2
    engine_processes: bool = True
    cors_origins: tuple[str, ...] = field(default_factory=tuple)
    max_queued: int = 32
    shutdown_grace_s: float = 20.0
    body_timeout_s: float = 30.0
    header_timeout_s: float = 10.0
    keep_alive_s: float = 5.0
    max_connections: int = 256
    queue: str = "local"
    stalled_after_s: float = 30.0

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> Settings:
        """Read ``OBSERVA_*`` variables from ``env`` (default: ``os.environ``)."""
        env = os.environ if env is None else env
        origins = tuple(
            o.strip() for o in env.get("OBSERVA_CORS_ORIGINS", "").split(",") if o.strip()
        )
        return cls(
            database_url=env.get("OBSERVA_DATABASE_URL") or default_database_url(env),
            api_key=env.get("OBSERVA_API_KEY") or None,
            max_body_bytes=_int(env, "OBSERVA_MAX_BODY_BYTES", cls.max_body_bytes),
            max_candidates=_int(env, "OBSERVA_MAX_CANDIDATES", cls.max_candidates),
            max_time_limit_s=_float(env, "OBSERVA_MAX_TIME_LIMIT_S", cls.max_time_limit_s),
            engine_workers=_int(env, "OBSERVA_ENGINE_WORKERS", cls.engine_workers),
            engine_processes=_bool(env, "OBSERVA_ENGINE_PROCESSES", cls.engine_processes),
            cors_origins=origins,
            max_queued=_int(env, "OBSERVA_MAX_QUEUED", cls.max_queued, minimum=0),
            shutdown_grace_s=_float(env, "OBSERVA_SHUTDOWN_GRACE_S", cls.shutdown_grace_s),
            body_timeout_s=_float(env, "OBSERVA_BODY_TIMEOUT_S", cls.body_timeout_s),
            header_timeout_s=_float(env, "OBSERVA_HEADER_TIMEOUT_S", cls.header_timeout_s),
            keep_alive_s=_float(env, "OBSERVA_KEEP_ALIVE_S", cls.keep_alive_s),
            max_connections=_int(env, "OBSERVA_MAX_CONNECTIONS", cls.max_connections),
            queue=_choice(env, "OBSERVA_QUEUE", QUEUES, cls.queue),
            stalled_after_s=_float(env, "OBSERVA_STALLED_AFTER_S", cls.stalled_after_s),
        )


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of this process, read from the environment once."""
    return Settings.from_env()
