"""/docs works offline: the Swagger UI comes from the service itself, not a CDN."""

import re


def test_docs_page_uses_bundled_assets(client):
    page = client.get("/docs")
    assert page.status_code == 200
    assert "cdn" not in page.text.lower()
    assets = re.findall(r'(?:src|href)="(/docs-assets/[^"]+)"', page.text)
    assert any(a.endswith("swagger-ui-bundle.js") for a in assets)
    for asset in assets:
        response = client.get(asset)
        assert response.status_code == 200 and len(response.content) > 100, asset
    assert client.get("/redoc").status_code == 404  # redoc would need a CDN: not offered


def test_docs_are_not_in_the_openapi_document(client):
    paths = client.get("/openapi.json").json()["paths"]
    assert "/docs" not in paths and not any(p.startswith("/docs-assets") for p in paths)


def test_vendored_swagger_ui_is_current_and_packaged():
    """Swagger UI >= 5 (reads OpenAPI 3.1), its version and licence recorded, and every vendored
    file shipped in the wheel by [tool.setuptools.package-data]."""
    import tomllib
    from pathlib import Path

    from app.docs import SWAGGER_UI_DIR

    version = (SWAGGER_UI_DIR / "VERSION").read_text().split()
    assert version[0] == "swagger-ui-dist" and int(version[1].split(".")[0]) >= 5
    assert (SWAGGER_UI_DIR / "LICENSE").read_text().lstrip().startswith("Apache License")
    root = Path(__file__).resolve().parents[2]
    patterns = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"
    ]["app"]
    app_dir = root / "app"
    shipped = {p for pattern in patterns for p in app_dir.glob(pattern) if p.is_file()}
    vendored = {p for p in SWAGGER_UI_DIR.iterdir() if p.is_file()}
    assert vendored and vendored <= shipped
