"""The one place where errors become HTTP responses.

* request-shape errors (pydantic) → 422, ``{"detail": [{"loc", "msg", "type"}]}``;
* core input errors (``ModelError``, ``SelectionError``, ``EstimationError``: all ``ValueError``)
  and :class:`InputError` → 422 in the same shape, the message naming the field;
* unknown ids → 404, a taken id → 409, a missing or wrong API key → 401, a body over the
  limit → 413 (``{"detail": "..."}``);
* a crashed engine worker → 503 (the pool restarts; retry);
* anything else is a bug: 500 with a generic message, logged with its traceback.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app.db import ConflictError
from app.runner import EngineUnavailableError

logger = logging.getLogger("observa")


class InputError(ValueError):
    """Bad input found by the service; ``loc`` is the field path, ``msg`` the sentence."""

    def __init__(self, loc: Sequence[str | int], msg: str) -> None:
        super().__init__(msg)
        self.loc = tuple(loc)
        self.msg = msg

    def __reduce__(self) -> tuple[type, tuple[tuple[str | int, ...], str]]:
        return (type(self), (self.loc, self.msg))  # picklable across engine worker processes


class NotFoundError(LookupError):
    """An id that is not in the store."""


@contextmanager
def at(*loc: str | int) -> Iterator[None]:
    """Re-raise a core ``ValueError`` inside the block as :class:`InputError` at ``loc``."""
    try:
        yield
    except InputError:
        raise
    except ValueError as exc:
        field = getattr(exc, "field", None)
        where = loc if loc or not isinstance(field, str) else field_loc(field)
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


async def _input(_request: Request, exc: InputError) -> JSONResponse:
    return JSONResponse(_detail(exc.loc, exc.msg, "value_error"), status_code=422)


async def _value(_request: Request, exc: ValueError) -> JSONResponse:
    return JSONResponse(_detail(["body"], str(exc), "value_error"), status_code=422)


async def _not_found(_request: Request, exc: NotFoundError) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=404)


async def _conflict(_request: Request, exc: ConflictError) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=409)


async def _unavailable(_request: Request, exc: EngineUnavailableError) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=503, headers={"Retry-After": "1"})


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    logger.exception("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
    return JSONResponse({"detail": "internal error; the service log has the details"}, 500)


def install(app: FastAPI) -> None:
    """Register every handler on ``app``."""
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(InputError, _input)
    app.add_exception_handler(ConflictError, _conflict)
    app.add_exception_handler(ValueError, _value)
    app.add_exception_handler(NotFoundError, _not_found)
    app.add_exception_handler(EngineUnavailableError, _unavailable)
    app.add_exception_handler(Exception, _unexpected)
