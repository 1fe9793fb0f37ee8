"""A small in-process sliding-window rate limiter (login attempts, annotation submissions).

The counts live in this process's memory: right for the embedded default (one ``serve``
process), but every process of a multi-process deployment (several uvicorn workers, several web
containers) counts on its own, so the effective limit is multiplied by the number of processes.
Such deployments need a shared store (e.g. Redis or a PostgreSQL table) behind the same
``check(key, limit, window_s)`` call. A restart forgets every count.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from app.errors import AppError

if TYPE_CHECKING:
    from app.config import Settings
    from app.users.models import User

# A login's per-IP budget is this many times the per-name one: a class of annotators signing in
# together from behind one NAT address must not lock each other out.
LOGIN_IP_FACTOR = 5
# Keys whose window has emptied are dropped every this many checks, so memory stays bounded by
# the keys active within one window.
_PURGE_EVERY = 1024


class RateLimited(AppError):
    """Too many requests for one key; ``retry_after`` says when the next one will be accepted."""

    status_code = 429

    def __init__(self, message: str, *, retry_after: float) -> None:
        super().__init__(message)
        self.retry_after = retry_after

    @property
    def headers(self) -> dict[str, str]:
        # Retry-After takes whole seconds; round up so a client that waits is never early.
        return {"Retry-After": str(max(1, math.ceil(self.retry_after)))}


class SlidingWindowLimiter:
    """At most ``limit`` events per key within any ``window_s`` seconds (an exact sliding log).

    Each key keeps the times of its accepted events (at most ``limit`` of them); a check drops
    the ones older than the window and refuses when ``limit`` remain. Refused events are not
    recorded, so a client that keeps hammering is let in again once its old events age out.
    Thread-safe: sync routes run in a thread pool.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._events: dict[str, deque[float]] = {}
        self._lock = threading.Lock()
        self._n_checks = 0
        self._max_window_s = 0.0

    def check(self, key: str, limit: int, window_s: float = 60.0) -> None:
        """Record one event for ``key``, or raise RateLimited if the window is full.

        A ``limit`` of 0 or less means no limit.
        """
        if limit <= 0:
            return
        with self._lock:
            now = self._clock()
            self._max_window_s = max(self._max_window_s, window_s)
            self._n_checks += 1
            if self._n_checks % _PURGE_EVERY == 0:
                self._purge(now)
            events = self._events.setdefault(key, deque())
            while events and events[0] <= now - window_s:
                events.popleft()
            if len(events) >= limit:
                retry_after = events[len(events) - limit] + window_s - now
                raise RateLimited(
                    f"too many requests: at most {limit} per {window_s:g} s; "
                    f"try again in {max(1, math.ceil(retry_after))} s",
                    retry_after=retry_after,
                )
            events.append(now)

    def reset(self) -> None:
        """Forget every count (tests; an admin clearing a lock-out)."""
        with self._lock:
            self._events.clear()

    def _purge(self, now: float) -> None:
        horizon = now - self._max_window_s
        stale = [k for k, ev in self._events.items() if not ev or ev[-1] <= horizon]
        for key in stale:
            del self._events[key]


# The process's limiter; see the module docstring for what "per process" implies.
LIMITER = SlidingWindowLimiter()


def check(key: str, limit: int, window_s: float = 60.0) -> None:
    """``LIMITER.check``: record one event for ``key`` or raise RateLimited (429)."""
    LIMITER.check(key, limit, window_s)


def reset() -> None:
    LIMITER.reset()


def limit_login(
    *, name: str, client_ip: str | None, settings: Settings, limiter: SlidingWindowLimiter = LIMITER
) -> None:
    """Count a sign-in attempt against its user name and its client address."""
    per_minute = settings.login_per_minute
    try:
        if client_ip:
            limiter.check(f"login:ip:{client_ip}", per_minute * LOGIN_IP_FACTOR)
        limiter.check(f"login:name:{name.strip().lower()}", per_minute)
    except RateLimited as e:
        raise RateLimited(
            f"too many sign-in attempts; try again in {max(1, math.ceil(e.retry_after))} s",
            retry_after=e.retry_after,
        ) from None


def limit_annotations(
    user: User, settings: Settings, *, limiter: SlidingWindowLimiter = LIMITER
) -> None:
    """Count one annotation submission by ``user``; admins are exempt (bulk imports)."""
    if user.role == "admin":
        return
    try:
        limiter.check(f"annotations:user:{user.id}", settings.annotations_per_minute)
    except RateLimited as e:
        raise RateLimited(
            f"too many sentences submitted: at most {settings.annotations_per_minute} per "
            f"minute; try again in {max(1, math.ceil(e.retry_after))} s",
            retry_after=e.retry_after,
        ) from None
