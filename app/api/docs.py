"""``/docs``: Swagger UI served from this server (the files the swagger-ui-py package ships,
Swagger UI 5, which reads OpenAPI 3.1), so the page loads no third-party script and runs under
the same Content-Security-Policy as the rest."""

from __future__ import annotations

import html
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS = "/docs/assets"

_PAGE = """<!doctype html>
<html lang="en">
<head>
  <meta charset="utf-8">
  <title>{title} - API</title>
  <link rel="stylesheet" href="{root}{assets}/swagger-ui.css">
  <link rel="icon" href="{root}/static/favicon.svg">
</head>
<body>
  <div id="swagger-ui" data-openapi-url="{root}{openapi_url}"></div>
  <script src="{root}{assets}/swagger-ui-bundle.js"></script>
  <script src="{root}/static/js/swagger-init.js"></script>
</body>
</html>
"""


def install_docs(app: FastAPI) -> None:
    """Mount Swagger UI's files and the page at ``/docs`` (create the app with docs_url=None)."""
    import swagger_ui  # type: ignore[import-untyped]

    files = Path(swagger_ui.__file__).resolve().parent / "static"
    app.mount(ASSETS, StaticFiles(directory=files), name="swagger-ui")

    @app.get("/docs", include_in_schema=False)
    def read_docs(request: Request) -> HTMLResponse:
        # Under a proxy's prefix (serve --root-path) every URL of the page carries it.
        scope = request.scope
        root = html.escape(str(scope.get("app_root_path", scope.get("root_path", ""))).rstrip("/"))
        return HTMLResponse(
            _PAGE.format(title=app.title, root=root, assets=ASSETS, openapi_url=app.openapi_url)
        )
