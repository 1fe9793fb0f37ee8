"""HTML pages: sign in/out and the home page; each tool page lives in its own module here."""

from __future__ import annotations

import secrets
from typing import Annotated
from urllib.parse import urlparse

from fastapi import APIRouter, Form, Request
from fastapi.responses import RedirectResponse, Response

from app.api.deps import (
    SESSION_COOKIE,
    SESSION_MAX_AGE_S,
    SessionDep,
    client_ip,
    new_session_cookie,
)
from app.users import service as user_service
from app.web.context import page_user, render, sign_in_redirect

router = APIRouter(include_in_schema=False)

DEACTIVATED_MESSAGE = "This account is deactivated. Ask an admin to reactivate it."


def _safe_next(target: str | None) -> str:
    """Only local paths: never redirect a signed-in user to another site."""
    if not target:
        return "/"
    parsed = urlparse(target)
    if parsed.scheme or parsed.netloc or not target.startswith("/") or target.startswith("//"):
        return "/"
    return target


@router.get("/login")
def login_page(request: Request, session: SessionDep, next: str | None = None) -> Response:
    if page_user(request, session) is not None:
        return RedirectResponse(_safe_next(next), status_code=303)
    return render(request, "login.html", None, next=_safe_next(next))


@router.post("/login")
def login(
    request: Request,
    session: SessionDep,
    name: Annotated[str, Form()] = "",
    password: Annotated[str, Form()] = "",
    next: Annotated[str, Form()] = "/",
) -> Response:
    from app.ratelimit import RateLimited, limit_login

    try:
        limit_login(
            name=name,
            client_ip=client_ip(request),
            settings=request.app.state.settings,
        )
    except RateLimited as e:
        return render(request, "login.html", None, status_code=429, error=str(e), name=name)
    user = user_service.authenticate(session=session, name=name.strip(), password=password)
    if user is None:
        deactivated = user_service.is_deactivated(
            session=session, name=name.strip(), password=password
        )
        return render(
            request,
            "login.html",
            None,
            status_code=403 if deactivated else 401,
            error=DEACTIVATED_MESSAGE if deactivated else "Wrong user name or password.",
            name=name,
            next=_safe_next(next),
        )
    cookie, _csrf = new_session_cookie(request, user)
    response = RedirectResponse(_safe_next(next), status_code=303)
    response.set_cookie(
        SESSION_COOKIE,
        cookie,
        max_age=SESSION_MAX_AGE_S,
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
    )
    return response


@router.post("/logout")
def logout(
    request: Request, session: SessionDep, csrf_token: Annotated[str, Form()] = ""
) -> Response:
    user = page_user(request, session)
    expected = str(getattr(request.state, "csrf", "") or "")
    if user is not None and not (expected and secrets.compare_digest(csrf_token, expected)):
        return Response("missing or wrong CSRF token", status_code=403)
    response = RedirectResponse("/login", status_code=303)
    response.delete_cookie(SESSION_COOKIE)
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
def home(request: Request, session: SessionDep) -> Response:
    user = page_user(request, session)
    if user is None:
        return sign_in_redirect(request)
    return render(request, "home.html", user)
