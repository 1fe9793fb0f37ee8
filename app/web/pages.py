"""HTML pages: sign in/out and the home page; each tool page lives in its own module here."""

from __future__ import annotations

from typing import Annotated
from urllib.parse import unquote, urlsplit

from fastapi import APIRouter, Form, Request
from fastapi.responses import RedirectResponse, Response

from app import auth
from app.deps import SessionDep, app_root
from app.errors import InvalidInput
from app.ratelimit import RateLimited
from app.routing import SIGN_IN, GuardedRoute, body_limit
from app.stats.first_steps import first_steps
from app.users.schemas import PASSWORD_MAX_CHARS
from app.users.service import SETUP_PASSWORD
from app.web.context import page_user, render
from app.web.templating import site_path

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)

DEACTIVATED_MESSAGE = "This account is deactivated. Ask an admin to reactivate it."
NEW_PASSWORD_MESSAGE = (
    "This is the password the README gives, which anyone can read. Choose a new one "
    "(at least 8 characters) to sign in."
)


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
    new_password: Annotated[str, Form(max_length=PASSWORD_MAX_CHARS)] = "",
    new_password_again: Annotated[str, Form(max_length=PASSWORD_MAX_CHARS)] = "",
    next: Annotated[str, Form(max_length=2000)] = "",
) -> Response:
    choosing = password == SETUP_PASSWORD  # the README's: sign-in asks for a new one first
    try:
        if choosing and new_password != new_password_again:
            raise InvalidInput("The two new passwords differ.")
        signed_in = auth.sign_in(
            request, session, name=name, password=password, new_password=new_password or None
        )
    except (
        auth.CrossSiteLogin,
        auth.AccountDeactivated,
        auth.NewPasswordRequired,
        RateLimited,
        auth.WrongCredentials,
        InvalidInput,
    ) as e:
        status_code = e.status_code
        error = {
            auth.WrongCredentials: "Wrong user name or password.",
            auth.AccountDeactivated: DEACTIVATED_MESSAGE,
            auth.NewPasswordRequired: NEW_PASSWORD_MESSAGE,
        }.get(type(e), str(e))
        asks_new = choosing and isinstance(e, auth.NewPasswordRequired | InvalidInput)
        response = render(
            request,
            "login.html",
            None,
            status_code=status_code,
            error=error,
            name=name,
            next=_safe_next(request, next),
            # The README's password is public: it may be sent back with the new one.
            setup_password=SETUP_PASSWORD if asks_new else None,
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
def home(request: Request, user: auth.AnnotatorPage, session: SessionDep) -> Response:
    # Researchers see the path from upload to describe, and which step is next.
    steps = first_steps(session) if user.has_role("researcher") else []
    next_step = next((i for i, step in enumerate(steps) if not step.done), None)
    return render(request, "home.html", user, steps=steps, next_step=next_step)
