"""The one Jinja2Templates instance; autoescaping is on for every .html template."""

from __future__ import annotations

from fastapi.templating import Jinja2Templates

from app.resources import resource_path

TEMPLATES_DIR = resource_path("templates")

templates = Jinja2Templates(directory=TEMPLATES_DIR)
