"""HTML pages: sign in/out and the home page; each tool page lives in its own module here."""

from __future__ import annotations

from typing import Annotated
from urllib.parse import unquote, urlsplit

from fastapi import APIRouter, Form, Request
from fastapi.responses import RedirectResponse, Response

from app import auth
from app.deps import SessionDep
from app.ratelimit import RateLimited
from app.routing import SIGN_IN, GuardedRoute, body_limit
from app.users.schemas import PASSWORD_MAX_CHARS
from app.web.context import page_user, render
from app.web.templating import app_root, site_path

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)

DEACTIVATED_MESSAGE = "This account is deactivated. Ask an admin to reactivate it."


def _safe_next(request: Request, target: str | None) -> str:
    """Where to go after signing in: a path of this app as the browser writes it (under the
    proxy's prefix, when there is one), else the home page. Never another site: no scheme or
    host, no ``//`` or backslash (browsers read ``/\\evil.example`` as ``//evil.example``), no
    control character or space, and no ``.``/``..`` segment that would climb out of the prefix.
    """
    home = site_path(request, "/")
    if not target or any(ord(char) < 0x21 or char in "\\\x7f" for char in target):
        return home
    parsed = urlsplit(target)
    if parsed.scheme or parsed.netloc or not target.startswith("/") or "//" in parsed.path:
        return home
    root = app_root(request)
    if parsed.path != root and not parsed.path.startswith(f"{root}/"):
        return home
    if any(unquote(part) in {".", ".."} for part in parsed.path.split("/")):
        return home
    return target


@router.get("/login")
def login_page(request: Request, session: SessionDep, next: str | None = None) -> Response:
    if page_user(request, session) is not None:
        return RedirectResponse(_safe_next(request, next), status_code=303)
    return render(request, "login.html", None, next=_safe_next(request, next))


@router.post("/login")
@body_limit(SIGN_IN)
def login(
    request: Request,
    session: SessionDep,
    name: Annotated[str, Form(max_length=64)] = "",
    password: Annotated[str, Form(max_length=PASSWORD_MAX_CHARS)] = "",
    next: Annotated[str, Form(max_length=2000)] = "",
) -> Response:
    try:
        signed_in = auth.sign_in(request, session, name=name, password=password)
    except (auth.CrossSiteLogin, auth.AccountDeactivated, RateLimited, auth.WrongCredentials) as e:
        status_code = e.status_code
        error = {
            auth.WrongCredentials: "Wrong user name or password.",
            auth.AccountDeactivated: DEACTIVATED_MESSAGE,
        }.get(type(e), str(e))
        response = render(
            request,
            "login.html",
            None,
            status_code=status_code,
            error=error,
            name=name,
            next=_safe_next(request, next),
        )
        if isinstance(e, RateLimited):
            response.headers.update(e.headers)
        return response
    redirect = RedirectResponse(_safe_next(request, next), status_code=303)
    auth.set_session_cookie(request, redirect, signed_in.secret)
    return redirect


@router.post("/logout")
@body_limit(SIGN_IN)
def logout(
    request: Request, session: SessionDep, csrf_token: Annotated[str, Form()] = ""
) -> Response:
    """End the session for good (the form carries the session's CSRF token)."""
    user = page_user(request, session)
    if user is not None and not auth.csrf_matches(request, csrf_token):
        return Response("missing or wrong CSRF token", status_code=403)
    response = RedirectResponse(site_path(request, "/login"), status_code=303)
    auth.sign_out(request, response, session)
    return response


@router.get("/favicon.ico")
def favicon() -> Response:
    """The icon, for clients that ask for it before reading a page's <link rel="icon">."""
    from fastapi.responses import FileResponse

    from app.resources import resource_path

    path = resource_path("static") / "favicon.svg"
    return FileResponse(
        path, media_type="image/svg+xml", headers={"Cache-Control": "max-age=86400"}
    )


@router.get("/")
def home(request: Request, user: auth.AnnotatorPage) -> Response:
    return render(request, "home.html", user)
