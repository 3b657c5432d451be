"""The one place where errors become HTTP responses.

* request-shape errors (pydantic) → 422, ``{"detail": [{"loc", "msg", "type"}]}``;
* :class:`core.errors.InputError` (every caller mistake the engine finds, and the app's own
  :class:`InputError`) → 422 in the same shape: ``loc`` the field path, ``msg`` the sentence;
* unknown ids → 404, a taken id → 409, a missing or wrong API key → 401, a body over the
  limit → 413 (``{"detail": "..."}``);
* a crashed engine worker, or a heavy call refused while the server stops → 503 (retry);
* a heavy call stopped at its time limit → 422 at ``time_limit_s``;
* a 405 lists in ``Allow`` every method the path serves;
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
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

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


class EngineTimeoutError(RuntimeError):
    """A heavy engine call ran past its time limit and was stopped (422 at ``time_limit_s``)."""

    def __init__(self, operation: str, limit_s: float) -> None:
        super().__init__(f"{operation} did not finish within {limit_s:g} s")
        self.operation = operation
        self.limit_s = limit_s

    def __reduce__(self) -> tuple[type, tuple[str, float]]:
        return (type(self), (self.operation, self.limit_s))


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


async def _timeout(_request: Request, exc: EngineTimeoutError) -> JSONResponse:
    msg = (
        f"the {exc.operation} did not finish within time_limit_s = {exc.limit_s:g} s and was"
        " stopped; raise time_limit_s (up to OBSERVA_MAX_TIME_LIMIT_S) or send less work"
    )
    return JSONResponse(_detail(["body", "time_limit_s"], msg, "value_error"), status_code=422)


def _documented_methods(request: Request) -> list[str] | None:
    """Methods of the documented path template this path belongs to, the most literal one
    first (``/v1/calibrations/csv`` before ``/v1/calibrations/{calibration_id}``); None when
    no documented template matches."""
    import re

    paths = request.app.openapi().get("paths", {})
    best: tuple[int, list[str]] | None = None
    for template, item in paths.items():
        pattern = "^" + re.sub(r"\\{[^/]+?\\}", "[^/]+", re.escape(template)) + "$"
        if re.match(pattern, request.url.path):
            rank = template.count("{")
            methods = sorted(m.upper() for m in item if m.upper() in _METHODS)
            if best is None or rank < best[0]:
                best = (rank, methods)
    return None if best is None else best[1]


#: Methods a 405's ``Allow`` may list.
_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")


def allowed_methods(request: Request) -> list[str]:
    """Every method served at this request's path, as documented (for a 405's ``Allow``);
    else probed through the router's own matching (nested routers count too)."""
    from starlette.routing import Match

    documented = _documented_methods(request)
    if documented is not None:
        return documented
    methods = set()
    for method in _METHODS:
        scope = {**request.scope, "method": method}
        if any(route.matches(scope)[0] == Match.FULL for route in request.app.router.routes):
            methods.add(method)
    return sorted(methods)


async def _http(request: Request, exc: StarletteHTTPException) -> Response:
    if exc.status_code == 405:
        allow = ", ".join(allowed_methods(request)) or str((exc.headers or {}).get("Allow", ""))
        return JSONResponse(
            {"detail": exc.detail}, status_code=405, headers={**(exc.headers or {}), "Allow": allow}
        )
    if exc.status_code == 400 and "parsing the body" in str(exc.detail):
        # FastAPI's own body parsing (routes not offloaded): malformed JSON is a 422 like
        # everywhere else.
        return JSONResponse(
            _detail(["body"], "the body is not valid JSON", "json_invalid"), status_code=422
        )
    return await http_exception_handler(request, exc)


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
    app.add_exception_handler(EngineTimeoutError, _timeout)
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(Exception, _unexpected)
