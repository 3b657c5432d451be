"""Interactive API documentation (``/docs``) served from the Swagger UI files vendored in
``app/static/swagger-ui/`` (npm ``swagger-ui-dist``, version in its ``VERSION`` file; refreshed by
``scripts/vendor_swagger_ui.py``), so that the page works on a cell controller without a network.
Swagger UI 5 is needed: FastAPI emits OpenAPI 3.1, which Swagger UI 4 cannot read."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS = "/docs-assets"
SWAGGER_UI_DIR = Path(__file__).resolve().parent / "static" / "swagger-ui"


def install_offline_docs(app: FastAPI) -> None:
    """Add ``GET /docs`` and its assets under ``/docs-assets`` (not in the OpenAPI document)."""
    app.mount(ASSETS, StaticFiles(directory=SWAGGER_UI_DIR), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    async def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title} — API documentation",
            swagger_js_url=f"{ASSETS}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSETS}/swagger-ui.css",
            swagger_favicon_url=f"{ASSETS}/favicon-32x32.png",
        )
