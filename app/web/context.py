"""What every page needs: the signed-in user (or a redirect to sign in) and the CSRF token."""

from __future__ import annotations

from typing import Any
from urllib.parse import quote

from fastapi import Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from sqlalchemy.orm import Session

from app.api.deps import read_session_cookie
from app.users.models import User
from app.web.templating import templates


def page_user(request: Request, session: Session) -> User | None:
    """The user of the session cookie (pages never use bearer tokens)."""
    data = read_session_cookie(request)
    if data is None:
        return None
    user = session.get(User, data.get("uid"))
    if user is None or not user.is_active:
        return None
    request.state.csrf = data.get("csrf")
    request.state.user_id = user.id  # for the access log
    return user


def sign_in_redirect(request: Request) -> RedirectResponse:
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    return RedirectResponse(f"/login?next={quote(target)}", status_code=303)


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
