"""The one Jinja2Templates instance; autoescaping is on for every .html template.

Behind a proxy that serves MotionScribe under a prefix (``serve --root-path /ms``), every link,
form, redirect and script request must carry that prefix. Templates write app paths through
``url('/clips')``; :func:`site_path` does the same in Python (redirects). The prefix also
reaches the browser scripts once, as ``<meta name="root-path">`` (read by static/js/url.js).
"""

from __future__ import annotations

from typing import Any

from fastapi.templating import Jinja2Templates
from jinja2 import pass_context
from starlette.requests import HTTPConnection

from app.deps import app_root
from app.resources import resource_path

TEMPLATES_DIR = resource_path("templates")

templates = Jinja2Templates(directory=TEMPLATES_DIR)


def site_path(request: HTTPConnection, path: str) -> str:
    """The path the browser must ask for to reach the app path ``path`` (``/clips`` ->
    ``/ms/clips``)."""
    if not path.startswith("/"):
        raise ValueError(f"an app path starts with '/': {path!r}")
    return app_root(request) + path


@pass_context
def _url(context: Any, path: str) -> str:
    return site_path(context["request"], path)


@pass_context
def _root_path(context: Any) -> str:
    return app_root(context["request"])


templates.env.globals["url"] = _url
templates.env.globals["root_path"] = _root_path
