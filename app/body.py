"""Request bodies validated off the event loop.

FastAPI parses and validates a declared body on the event loop; for a selection over 2,000
candidates that is ~15 ms of GIL-holding work per request, and a burst of such requests would
delay ``/healthz``. :func:`offloaded_body` makes a route read its raw body on the loop and run
``Model.model_validate_json`` in a worker thread instead (bodies over
:data:`INLINE_BODY_BYTES`; small ones, e.g. an fk call's, are validated inline), with the same
422 shape (``loc`` starting with ``"body"``). The OpenAPI document is generated from the
undecorated endpoint (:func:`docs_router`), so it is exactly what FastAPI would publish for the
declared body.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Annotated, Any, get_type_hints

from fastapi import APIRouter, Depends, Request
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from pydantic import BaseModel, ValidationError

from app.runner import in_thread

DOCS_ENDPOINT = "__observa_docs_endpoint__"
#: Bodies up to this size are validated on the event loop (tens of microseconds: under CPU
#: contention a thread hop costs more wall time than it saves); larger ones in a thread.
INLINE_BODY_BYTES = 16 * 1024


def _body_parser(model: type[BaseModel]) -> Callable[[Request], Any]:
    async def parse(request: Request) -> BaseModel:
        raw = await request.body()
        try:
            if len(raw) <= INLINE_BODY_BYTES:
                return model.model_validate_json(raw)
            return await in_thread(model.model_validate_json, raw)
        except ValidationError as exc:
            errors = [
                {**e, "loc": ("body", *e.get("loc", ()))} for e in exc.errors(include_url=False)
            ]
            raise RequestValidationError(errors) from None

    return parse


def offloaded_body(endpoint: Callable[..., Any]) -> Callable[..., Any]:
    """Decorate an endpoint whose parameter ``body`` is a pydantic model (see module doc)."""
    hints = get_type_hints(endpoint, include_extras=True)
    model = hints["body"]
    signature = inspect.signature(endpoint)
    parameters = []
    for name, param in signature.parameters.items():
        annotation = hints.get(name, param.annotation)
        if name == "body":
            annotation = Annotated[model, Depends(_body_parser(model))]
        parameters.append(param.replace(annotation=annotation))

    @functools.wraps(endpoint)
    async def wrapper(*args: Any, **kwargs: Any) -> Any:
        return await endpoint(*args, **kwargs)

    wrapper.__signature__ = signature.replace(  # type: ignore[attr-defined]
        parameters=parameters, return_annotation=hints.get("return", signature.return_annotation)
    )
    setattr(wrapper, DOCS_ENDPOINT, endpoint)
    return wrapper


def docs_router(router: APIRouter) -> APIRouter:
    """A copy of ``router`` for the OpenAPI document: offloaded endpoints declared as written."""
    out = APIRouter()
    for route in router.routes:
        if not isinstance(route, APIRoute):
            raise TypeError(f"docs_router: unexpected route type {type(route).__name__}")
        out.add_api_route(
            route.path,
            getattr(route.endpoint, DOCS_ENDPOINT, route.endpoint),
            response_model=route.response_model,
            status_code=route.status_code,
            tags=route.tags,
            dependencies=route.dependencies,
            summary=route.summary,
            description=route.description,
            response_description=route.response_description,
            responses=route.responses,
            deprecated=route.deprecated,
            methods=route.methods,
            operation_id=route.operation_id,
            include_in_schema=route.include_in_schema,
            response_class=route.response_class,
            name=route.name,
            openapi_extra=route.openapi_extra,
        )
    return out
