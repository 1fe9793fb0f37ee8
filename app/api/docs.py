"""``/docs``: Swagger UI served from this server (the files the swagger-ui-py package ships,
Swagger UI 5, which reads OpenAPI 3.1), so the page loads no third-party script and runs under
the same Content-Security-Policy as the rest."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS = "/docs/assets"

_PAGE = """<!doctype html>
<html lang="en">
<head>
  <meta charset="utf-8">
  <title>{title} - API</title>
  <link rel="stylesheet" href="{assets}/swagger-ui.css">
  <link rel="icon" href="/static/favicon.svg">
</head>
<body>
  <div id="swagger-ui" data-openapi-url="{openapi_url}"></div>
  <script src="{assets}/swagger-ui-bundle.js"></script>
  <script src="/static/js/swagger-init.js"></script>
</body>
</html>
"""


def install_docs(app: FastAPI) -> None:
    """Mount Swagger UI's files and the page at ``/docs`` (create the app with docs_url=None)."""
    import swagger_ui  # type: ignore[import-untyped]

    files = Path(swagger_ui.__file__).resolve().parent / "static"
    app.mount(ASSETS, StaticFiles(directory=files), name="swagger-ui")
    page = _PAGE.format(title=app.title, assets=ASSETS, openapi_url=app.openapi_url)

    @app.get("/docs", include_in_schema=False)
    def read_docs() -> HTMLResponse:
        return HTMLResponse(page)
