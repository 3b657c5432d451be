"""The one place where errors become HTTP responses.

* request-shape errors (pydantic) → 422, ``{"detail": [{"loc", "msg", "type"}]}``;
* :class:`core.errors.InputError` (every caller mistake the engine finds, and the app's own
  :class:`InputError`) → 422 in the same shape: ``loc`` the field path, ``msg`` the sentence;
* unknown ids → 404, a taken id → 409, a missing or wrong API key → 401, a body over the
  limit → 413 (``{"detail": "..."}``);
* a crashed engine worker → 503 (the pool restarts; retry);
* anything else is a defect of ours: 500 ``{"detail", "request_id"}`` with an ``X-Request-ID``
  header (no trace, no path), logged with its traceback and the request id.

This module imports nothing from :mod:`app.runner`; the runner imports its error classes from here.
"""

from __future__ import annotations

import logging
import math
import re
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app.db import ConflictError
from core.errors import InputError as CoreInputError

logger = logging.getLogger("observa")

#: Header carrying the request id (incoming when well-formed, else assigned; always answered).
REQUEST_ID_HEADER = "X-Request-ID"


def _dotted(loc: Sequence[str | int]) -> str | None:
    """``("body", "q", 1)`` → ``"q[1]"``: the field path of a location in core's notation."""
    out = ""
    for part in loc[1:] if loc and loc[0] == "body" else loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or None


class InputError(CoreInputError):
    """Bad input found by the service; ``loc`` is the field path, ``msg`` the sentence
    (``field`` is the same path in core's dotted notation)."""

    def __init__(self, loc: Sequence[str | int], msg: str) -> None:
        super().__init__(msg)
        self.field = _dotted(loc)
        self.loc = tuple(loc)
        self.msg = msg

    def __reduce__(self) -> tuple[type, tuple[tuple[str | int, ...], str]]:  # type: ignore[override]
        return (type(self), (self.loc, self.msg))  # picklable across engine worker processes


class NotFoundError(LookupError):
    """An id that is not in the store."""


class EngineUnavailableError(RuntimeError):
    """A worker process died (e.g. killed for memory); the pool was restarted: retry (503)."""


class EngineDefect(RuntimeError):
    """A non-input exception raised by an engine call (a bug: 500), carried back from a worker
    process as plain strings: the original type's name, its message and its formatted
    traceback (logged, never sent to the client)."""

    def __init__(self, kind: str, message: str, trace: str) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.message = message
        self.trace = trace

    @classmethod
    def of(cls, exc: BaseException) -> EngineDefect:
        """The defect describing ``exc`` (with its traceback)."""
        trace = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        return cls(type(exc).__qualname__, str(exc), trace)

    def __reduce__(self) -> tuple[type, tuple[str, str, str]]:
        return (type(self), (self.kind, self.message, self.trace))


@contextmanager
def at(*loc: str | int) -> Iterator[None]:
    """Re-raise a core :class:`core.errors.InputError` inside the block as :class:`InputError`
    at ``("body", *loc)`` (or at the core error's ``field`` when no ``loc`` is given). Any other
    exception passes through untouched (a defect, 500)."""
    try:
        yield
    except InputError:
        raise
    except CoreInputError as exc:
        where = loc if loc or exc.field is None else field_loc(exc.field)
        raise InputError(("body", *where), str(exc)) from exc


_FIELD_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def field_loc(field: str) -> tuple[str | int, ...]:
    """A core error's dotted/indexed field path as a loc: ``"work.q[2][1]"`` → ``("work", "q",
    2, 1)`` (pydantic's shape, so clients read engine and schema errors alike)."""
    parts: list[str | int] = []
    for name, index in _FIELD_PART.findall(field):
        parts.append(int(index) if index else name)
    return tuple(parts) or (field,)


def _clean(value: Any) -> Any:
    """JSON-safe copy: non-finite floats become strings, other odd objects their repr."""
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, str | int | bool) or value is None:
        return value
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return repr(value)


def _detail(loc: Sequence[Any], msg: str, kind: str) -> dict[str, Any]:
    return {"detail": [{"loc": list(loc), "msg": msg, "type": kind}]}


def request_id(request: Request) -> str:
    """The id :class:`app.middleware.RequestIdMiddleware` gave this request ("-" if none)."""
    return str(getattr(request.state, "request_id", "-"))


async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = []
    for error in exc.errors():
        item = {
            "loc": _clean(list(error.get("loc", ()))),
            "msg": str(error.get("msg", "")),
            "type": str(error.get("type", "value_error")),
        }
        if "ctx" in error:
            item["ctx"] = _clean(error["ctx"])
        errors.append(item)
    return JSONResponse({"detail": errors}, status_code=422)


async def _input(_request: Request, exc: CoreInputError) -> JSONResponse:
    if isinstance(exc, InputError):
        return JSONResponse(_detail(exc.loc, exc.msg, "value_error"), status_code=422)
    loc = ["body"] if exc.field is None else ["body", exc.field]
    return JSONResponse(_detail(loc, str(exc), "value_error"), status_code=422)


async def _not_found(_request: Request, exc: NotFoundError) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=404)


async def _conflict(_request: Request, exc: ConflictError) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=409)


async def _unavailable(_request: Request, exc: EngineUnavailableError) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=503, headers={"Retry-After": "1"})


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    rid = request_id(request)
    if isinstance(exc, EngineDefect):  # the worker's traceback, which the local one lacks
        logger.error(
            "request %s: engine defect on %s %s\n%s",
            rid,
            request.method,
            request.url.path,
            exc.trace,
        )
    else:
        logger.exception(
            "request %s: unhandled error on %s %s",
            rid,
            request.method,
            request.url.path,
            exc_info=exc,
        )
    return JSONResponse(
        {"detail": "internal error; the service log has the details", "request_id": rid},
        status_code=500,
        headers={REQUEST_ID_HEADER: rid},
    )


def install(app: FastAPI) -> None:
    """Register every handler on ``app``."""
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(CoreInputError, _input)
    app.add_exception_handler(ConflictError, _conflict)
    app.add_exception_handler(NotFoundError, _not_found)
    app.add_exception_handler(EngineUnavailableError, _unavailable)
    app.add_exception_handler(Exception, _unexpected)
