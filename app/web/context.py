"""What every page needs: the signed-in user (or a redirect to sign in) and the CSRF token.

Pages take their user from the guards in :mod:`app.auth` (``AnnotatorPage``, ``ResearcherPage``,
``AdminPage``); :func:`install_page_errors` turns a failed guard into the sign-in redirect or the
403 page.
"""

from __future__ import annotations

from typing import Any
from urllib.parse import quote

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.auth import PageForbidden, PageSignInRequired, page_user
from app.users.models import User
from app.web.templating import site_path, templates

__all__ = ["forbidden", "install_page_errors", "page_user", "render", "sign_in_redirect"]


def sign_in_redirect(request: Request) -> RedirectResponse:
    """To the sign-in page, then back: ``next`` is the path the browser asked for, the proxy's
    prefix included (``request.url.path`` carries the root path)."""
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    return RedirectResponse(site_path(request, f"/login?next={quote(target)}"), status_code=303)


def render(
    request: Request, template: str, user: User | None, status_code: int = 200, **context: Any
) -> HTMLResponse:
    return templates.TemplateResponse(
        request,
        template,
        {"user": user, "csrf_token": getattr(request.state, "csrf", None), **context},
        status_code=status_code,
    )


def forbidden(request: Request, user: User, role: str) -> Response:
    return render(request, "forbidden.html", user, status_code=403, role=role)


# Paths (below the root path) that are never pages: their 404 stays the API's JSON.
_NOT_PAGES = ("/api/", "/static/", "/openapi.json", "/docs", "/metrics", "/healthz", "/readyz")


def wants_page(request: Request) -> bool:
    """A browser asking for a page: HTML accepted, and not a path of the API or its files."""
    path = request.url.path
    root = request.scope.get("root_path", "")
    if root and path.startswith(root):
        path = path[len(root) :]
    if path.startswith(_NOT_PAGES):
        return False
    return "text/html" in request.headers.get("accept", "")


def _signed_in_user(request: Request) -> User | None:
    """The cookie's user, read for an error page (detached: the session closes here)."""
    with request.app.state.session_factory() as session:
        user = page_user(request, session)
        if user is not None:
            session.expunge(user)
        return user


def install_page_errors(app: FastAPI) -> None:
    """Answer the page guards' refusals with pages, not JSON, and an unknown page's address
    with an HTML 404 that has the site's navigation (the API keeps its JSON)."""

    async def _sign_in(request: Request, _exc: Exception) -> Response:
        return sign_in_redirect(request)

    async def _forbidden(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, PageForbidden)
        return forbidden(request, exc.user, exc.role)

    async def _not_found(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, StarletteHTTPException)
        if not wants_page(request):
            return JSONResponse({"detail": exc.detail}, status_code=404, headers=exc.headers)
        user = await run_in_threadpool(_signed_in_user, request)
        return render(request, "not_found.html", user, status_code=404)

    app.add_exception_handler(PageSignInRequired, _sign_in)
    app.add_exception_handler(PageForbidden, _forbidden)
    app.add_exception_handler(404, _not_found)
