"""Sign in and out with a password (browsers get a session cookie), and who am I."""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request, Response, status
from pydantic import ValidationError

from app import auth
from app.auth import CurrentUser
from app.deps import SessionDep
from app.errors import InvalidInput
from app.routing import MAX_JSON_DEPTH, SIGN_IN, GuardedRoute, body_limit, json_depth
from app.users.models import User
from app.users.schemas import LoginRequest, LoginResult, Me, UserPublic

router = APIRouter(route_class=GuardedRoute)

_LOGIN_BODY = {
    "required": True,
    "content": {
        "application/json": {"schema": LoginRequest.model_json_schema()},
        "application/x-www-form-urlencoded": {"schema": LoginRequest.model_json_schema()},
    },
}


async def login_request(request: Request) -> LoginRequest:
    """The sign-in form, sent as JSON or as an HTML form."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    raw: Any
    if content_type == "application/json":
        try:
            body = await request.body()  # at most SIGN_IN_BODY_MAX_BYTES (the route)
            if json_depth(body) > MAX_JSON_DEPTH:
                raise InvalidInput(f"the JSON body nests deeper than {MAX_JSON_DEPTH} levels")
            raw = json.loads(body)
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise InvalidInput("the body is not valid JSON") from None
    elif content_type in {"application/x-www-form-urlencoded", "multipart/form-data"}:
        async with request.form(max_files=0, max_fields=8, max_part_size=4096) as form:
            raw = {key: value for key, value in form.items() if isinstance(value, str)}
    else:
        raise InvalidInput("send name and password as JSON or as a form")
    try:
        return LoginRequest.model_validate(raw)
    except ValidationError:
        raise InvalidInput("send a user name and a password (as JSON or form fields)") from None


@router.post("/auth/login", openapi_extra={"requestBody": _LOGIN_BODY})
@body_limit(SIGN_IN)
def login(
    request: Request,
    response: Response,
    credentials: Annotated[LoginRequest, Depends(login_request)],
    session: SessionDep,
) -> LoginResult:
    """Sign in with name and password; sets the session cookie and returns the CSRF token.

    Refused (403) when the browser says another site sent it, and for the password README's
    first command sets unless ``new_password`` replaces it; 429 after too many failures.
    """
    signed_in = auth.sign_in(
        request,
        session,
        name=credentials.name,
        password=credentials.password,
        new_password=credentials.new_password,
    )
    auth.set_session_cookie(request, response, signed_in.secret)
    return LoginResult(
        user=UserPublic.model_validate(signed_in.user), csrf_token=signed_in.csrf_token
    )


@router.post("/auth/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(
    request: Request,
    response: Response,
    session: SessionDep,
    _user: Annotated[User | None, Depends(auth.optional_user)],
) -> None:
    """Sign out: ends the session for good and clears its cookie (send the CSRF token)."""
    auth.sign_out(request, response, session)


@router.get("/auth/me")
def read_me(request: Request, user: CurrentUser) -> Me:
    """The signed-in user, how they signed in, and (for cookie sessions) the CSRF token."""
    if getattr(request.state, "auth", "token") == "cookie":
        return Me(
            user=UserPublic.model_validate(user), csrf_token=request.state.csrf, auth="cookie"
        )
    return Me(user=UserPublic.model_validate(user), csrf_token=None, auth="token")
