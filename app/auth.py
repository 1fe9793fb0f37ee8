"""Who is asking, and may they: sessions, bearer tokens, CSRF and role checks, for api and web.

Two ways to be signed in:

- ``Authorization: Bearer <token>`` (API clients): a token row looked up by its SHA-256.
- The ``ms_session`` cookie (browsers): a random secret naming a row of ``user_sessions``
  (:mod:`app.users.sessions`). Logging out revokes the row; a password change or deactivation
  revokes all of the user's rows. Cookie requests that change state carry the session's CSRF
  token (``X-CSRF-Token``, or the ``csrf_token`` form field of the sign-out form).

Signing in is refused when the browser says the request came from another site
(:func:`check_login_origin`), so a page elsewhere cannot sign a visitor into the attacker's
account (login CSRF).

Pages use the same lookups through :func:`require_page`: a visitor who is not signed in is sent
to the sign-in page, one without the role gets the 403 page (``app/web`` renders both).
"""

from __future__ import annotations

import secrets
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Request, Response
from sqlalchemy.orm import Session

from app import ratelimit
from app.db_driver import DriverConnection, driver_connection
from app.deps import SessionDep, app_root, request_settings
from app.errors import AppError, InvalidInput
from app.users import service as user_service
from app.users import sessions as session_service
from app.users.models import ROLE_RANK, User, UserSession

SESSION_COOKIE = "ms_session"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
# What Sec-Fetch-Site may say of a sign-in: our own page, or the user typing/bookmarking.
# "same-site" is refused too: another port of the same host is the same site (ports do not
# count), and so are sibling subdomains, none of which is this application.
LOGIN_FETCH_SITES = frozenset({"same-origin", "none"})


class Unauthorized(AppError):
    status_code = 401
    headers = {"WWW-Authenticate": "Bearer"}


class Forbidden(AppError):
    status_code = 403


class WrongCredentials(AppError):
    status_code = 401


class CrossSiteLogin(Forbidden):
    """A sign-in submitted by another site's page."""


class AccountDeactivated(Forbidden):
    """The right password for an account an admin has switched off."""


class NewPasswordRequired(Forbidden):
    """The right password, but the one README's first command sets: choose another first."""


def client_ip(request: Request) -> str | None:
    """The client's address: the one place rate limits, logs and audits take it from.

    ``serve`` runs uvicorn with its proxy-headers handling: when the peer is one of
    ``--forwarded-allow-ips``, uvicorn has already replaced the peer address with the client's
    from ``X-Forwarded-For`` (and the scheme with ``X-Forwarded-Proto``); from anyone else those
    headers are ignored, so a client cannot choose its own address.
    """
    return request.client.host if request.client else None


# --- signing in and out -------------------------------------------------------------------------


def _own_origin(request: Request) -> str:
    host = request.headers.get("host", "")
    return f"{request.url.scheme}://{host}".lower()


def check_login_origin(request: Request) -> None:
    """Refuse a sign-in that a browser says another site's page sent.

    Browsers since 2020-2023 send ``Sec-Fetch-Site`` on every request, and scripts cannot
    forge it; it decides when present. Otherwise ``Origin``, when sent, must be this
    server's own. Clients that send neither (curl, scripts) are not browsers a page could
    drive, and pass.
    """
    fetch_site = request.headers.get("sec-fetch-site")
    if fetch_site is not None:
        if fetch_site.strip().lower() not in LOGIN_FETCH_SITES:
            raise CrossSiteLogin(
                f"sign-in refused: it was sent from another site (Sec-Fetch-Site: {fetch_site})"
            )
        return
    origin = request.headers.get("origin")
    if origin is not None and origin.strip().lower() != _own_origin(request):
        raise CrossSiteLogin(f"sign-in refused: it was sent from another site ({origin})")


@dataclass(frozen=True)
class SignedIn:
    user: User
    secret: str  # for the cookie only
    csrf_token: str


def sign_in(
    request: Request,
    session: Session,
    *,
    name: str,
    password: str,
    new_password: str | None = None,
) -> SignedIn:
    """A new session for a right name and password sent from this site; raises otherwise.

    Order matters: the origin check and the rate limit come before the (deliberately slow)
    password hash, so neither a cross-site page nor a flood costs argon2 time. The password
    README's first command sets (``SETUP_PASSWORD``) signs in only with a ``new_password``,
    which replaces it. A session the browser already had ends: one sign-in, one session.
    """
    check_login_origin(request)
    settings = request_settings(request)
    with ratelimit.login_attempt(
        request.app.state.rate_limiter,
        name=name,
        client_ip=client_ip(request),
        per_minute=settings.login_per_minute,
    ) as attempt:
        checked = user_service.check_password(session=session, name=name.strip(), password=password)
        if checked.deactivated:
            raise AccountDeactivated("this account is deactivated: ask an admin to reactivate it")
        user = checked.user
        if user is None:
            raise WrongCredentials("wrong user name or password")
        if password == user_service.SETUP_PASSWORD:
            if not new_password:
                raise NewPasswordRequired(
                    "this is the password README's first command sets, which anyone can read: "
                    "choose a new one (at least 8 characters) to sign in"
                )
            if new_password == user_service.SETUP_PASSWORD:
                raise InvalidInput("choose a password other than the README's")
            user_service.set_password(session=session, user=user, password=new_password)
        attempt.succeeded()
    previous = cookie_session(request, session)
    if previous is not None:
        session_service.revoke(session=session, session_id=previous.id)
    row, secret = session_service.create(
        session=session,
        user=user,
        max_age_s=settings.session_max_age_s,
        address=client_ip(request),
        user_agent=request.headers.get("user-agent"),
    )
    return SignedIn(user=user, secret=secret, csrf_token=row.csrf_token)


def set_session_cookie(request: Request, response: Response, secret: str) -> None:
    response.set_cookie(
        SESSION_COOKIE,
        secret,
        max_age=int(request_settings(request).session_max_age_s),
        path=app_root(request) or "/",  # under --root-path, only this application's paths
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
    )


def clear_session_cookie(request: Request, response: Response) -> None:
    response.delete_cookie(
        SESSION_COOKIE,
        path=app_root(request) or "/",
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
    )


def sign_out(request: Request, response: Response, session: Session) -> None:
    """Revoke the request's session (if any) and clear its cookie."""
    row = cookie_session(request, session)
    if row is not None:
        session_service.revoke(session=session, session_id=row.id)
    clear_session_cookie(request, response)


# --- who is asking ------------------------------------------------------------------------------


def cookie_session(request: Request, session: Session) -> UserSession | None:
    """The live session of the request's cookie, looked up once per request."""
    if hasattr(request.state, "user_session"):
        cached: UserSession | None = request.state.user_session
        return cached
    secret = request.cookies.get(SESSION_COOKIE)
    row = session_service.lookup(session=session, secret=secret) if secret else None
    request.state.user_session = row
    if row is not None:
        request.state.csrf = row.csrf_token
        request.state.user_id = row.user_id  # for the access log
    return row


def csrf_matches(request: Request, sent: str | None) -> bool:
    expected = str(getattr(request.state, "csrf", "") or "")
    return bool(sent and expected and secrets.compare_digest(sent, expected))


def optional_user(request: Request, session: SessionDep) -> User | None:
    """The user of the bearer token or the session cookie, or None; 401/403 for bad ones."""
    header = request.headers.get("authorization", "")
    if header:
        scheme, _, token = header.partition(" ")
        if scheme.lower() != "bearer" or not token:
            raise Unauthorized("Authorization header must be 'Bearer <token>'")
        user = user_service.user_for_token(session=session, token=token.strip())
        if user is None:
            raise Unauthorized("invalid or revoked API token")
        request.state.auth = "token"
        request.state.user_id = user.id  # for the access log
        return user
    row = cookie_session(request, session)
    if row is None:
        return None
    if request.method not in SAFE_METHODS and not csrf_matches(
        request, request.headers.get("x-csrf-token")
    ):
        raise Forbidden("missing or wrong CSRF token")
    request.state.auth = "cookie"
    return row.user


def _signed_in(user: User | None) -> User:
    if user is None:
        raise Unauthorized("sign in or send a bearer token")
    return user


def _with_role(user: User, role: str) -> User:
    if not user.has_role(role):
        raise Forbidden(f"this needs the {role} role (you are {user.role})")
    return user


# --- the gate: who is asking, before a route's body is read (app/routing.py) --------------------


@dataclass(frozen=True)
class GateRequirement:
    """What a dependency below needs of the user; GuardedRoute checks it before the body."""

    role: str
    page: bool = False  # a page guard: sign-in redirect and 403 page, not 401/403 JSON

    def rank(self) -> int:
        return ROLE_RANK[self.role]


# The dependencies that need a user, each with what it needs. Filled where they are made, so a
# new role check is known to the gate without a list to keep in step.
_GATED: dict[Callable[..., Any], GateRequirement] = {}


def gate_requirement(call: Callable[..., Any] | None) -> GateRequirement | None:
    return _GATED.get(call) if call is not None else None


def pass_gate(request: Request, requirement: GateRequirement) -> None:
    """Raise what the dependency would (401, 403, sign-in redirect, 403 page) unless the
    request's user meets ``requirement``; else keep the user for :func:`gate_user`.

    Runs in the threadpool before any of the body is read. The route's own dependencies then
    look the user up again in the request's session, so this one's session row is dropped.
    """
    state = request.app.state
    user: User
    if requirement.page:
        with state.session_factory() as session:
            user = _page_guard(request, session, requirement.role)
    else:
        with driver_connection(state.engine) as connection:
            user = user_with_role(
                request,
                requirement.role,
                connection=connection,
                session_factory=state.session_factory,
            )
    if hasattr(request.state, "user_session"):
        del request.state.user_session
    request.state.gate_user = user


def gate_user(role: str) -> Callable[[Request], Awaitable[User]]:
    """The user the gate found, for a route that does all its database work in one threadpool
    call of its own and should not look the user up a second time. A plain User: read id, name
    and role; do not change it (:func:`user_with_role`)."""

    async def passed(request: Request) -> User:
        user: User | None = getattr(request.state, "gate_user", None)
        if user is None:  # a bug: gate_user on a route that is not gated
            raise RuntimeError("gate_user() needs a GuardedRoute that reads a body")
        return user

    _GATED[passed] = GateRequirement(role)
    return passed


# The checks after the look-up are async: they touch no database, and FastAPI runs a plain
# def dependency in the threadpool (a hop there and back per check).
async def current_user(user: Annotated[User | None, Depends(optional_user)]) -> User:
    return _signed_in(user)


_GATED[current_user] = GateRequirement("annotator")  # every role ranks at least annotator
CurrentUser = Annotated[User, Depends(current_user)]


def require_role(role: str) -> Callable[[User], Awaitable[User]]:
    async def check(user: CurrentUser) -> User:
        return _with_role(user, role)

    _GATED[check] = GateRequirement(role)
    return check


def user_with_role(
    request: Request,
    role: str,
    *,
    connection: DriverConnection,
    session_factory: Callable[[], Session],
) -> User:
    """Who ``Depends(require_role(role))`` would give, same errors, for a route that does all
    its database work in one threadpool call on the driver's connection (:mod:`app.db_driver`)
    and looks the user up there.

    A bearer token's user comes from one statement on ``connection``
    (:func:`app.users.service.token_owner`): a plain User to read id, name and role from,
    not one to change. Cookie sessions are looked up as for every other route, in a session
    of their own that is closed before this returns.
    """
    header = request.headers.get("authorization", "")
    if not header:
        with session_factory() as session:
            return _with_role(_signed_in(optional_user(request, session)), role)
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token:
        raise Unauthorized("Authorization header must be 'Bearer <token>'")
    user = user_service.token_owner(connection=connection, token=token.strip())
    if user is None:
        raise Unauthorized("invalid or revoked API token")
    request.state.auth = "token"
    request.state.user_id = user.id  # for the access log
    return _with_role(user, role)


AnnotatorUser = Annotated[User, Depends(require_role("annotator"))]
ResearcherUser = Annotated[User, Depends(require_role("researcher"))]
AdminUser = Annotated[User, Depends(require_role("admin"))]


# --- pages --------------------------------------------------------------------------------------


class PageSignInRequired(Exception):
    """A page was asked for without a session: app/web answers with a redirect to /login."""


class PageForbidden(Exception):
    """A page needs a role the signed-in user lacks: app/web answers with the 403 page."""

    def __init__(self, user: User, role: str) -> None:
        super().__init__(f"this page needs the {role} role")
        self.user = user
        self.role = role


def page_user(request: Request, session: Session) -> User | None:
    """The user of the session cookie (pages never use bearer tokens)."""
    row = cookie_session(request, session)
    return row.user if row is not None else None


def _page_guard(request: Request, session: Session, role: str) -> User:
    user = page_user(request, session)
    if user is None:
        raise PageSignInRequired()
    if not user.has_role(role):
        # The 403 page is rendered after this request's session rolled back, which would
        # expire the user's attributes; detached, they stay as loaded.
        session.expunge(user)
        raise PageForbidden(user, role)
    return user


def require_page(role: str) -> Callable[[Request, Session], User]:
    """The page guard: the signed-in user with ``role``, else sign-in redirect or 403 page."""

    def guard(request: Request, session: SessionDep) -> User:
        return _page_guard(request, session, role)

    _GATED[guard] = GateRequirement(role, page=True)
    return guard


AnnotatorPage = Annotated[User, Depends(require_page("annotator"))]
ResearcherPage = Annotated[User, Depends(require_page("researcher"))]
AdminPage = Annotated[User, Depends(require_page("admin"))]
