"""Rate limits shared by every web process: sign-in attempts, sentences, describe calls.

The counts live where all processes see them: a table of this database by default (atomic
upserts on SQLite and PostgreSQL, so the embedded default needs nothing more), or Redis when
``MOTIONSCRIBE_REDIS_URL`` is set (one Lua script per hit). Both count the same way: a sliding
window estimated from two fixed windows (the previous window's count weighted by how much of it
still overlaps the sliding one, plus the current count), which needs one small row per key and
admits at most ``limit`` events in any window, give or take the estimate's rounding.

Refused events are not counted, so a client that keeps hammering is let in again as its old
events age out; :meth:`RateLimiter.refund` takes back an event that should not count (a sign-in
that succeeded: only failed attempts use up the budget).
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol, cast

from sqlalchemy import Float, Integer, String, Table, bindparam, case, delete, event, select, update
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base, sqlite_writer
from app.db_driver import DriverConnection, driver_connection
from app.errors import AppError

# A login's per-address budget is this many times the per-(name, address) one: a class of
# annotators signing in together from behind one NAT address must not lock each other out.
LOGIN_IP_FACTOR = 5
# Rows untouched for this long are deleted (every _PURGE_EVERY hits): longer than any window.
_STALE_S = 3600.0
_PURGE_EVERY = 1000


class RateLimited(AppError):
    """Too many requests for one key; ``retry_after`` says when the next one will be accepted."""

    status_code = 429

    def __init__(self, message: str, *, retry_after: float) -> None:
        super().__init__(message)
        self.retry_after = retry_after

    @property
    def headers(self) -> dict[str, str]:
        # Retry-After takes whole seconds; round up so a client that waits is never early.
        return {"Retry-After": str(_whole_seconds(self.retry_after))}


def _whole_seconds(seconds: float) -> int:
    return max(1, math.ceil(seconds))


class RateLimitCounter(Base):
    """One key's counts in its current and previous fixed window."""

    __tablename__ = "rate_limit_counters"

    name: Mapped[str] = mapped_column(String(255), primary_key=True)
    window_index: Mapped[int]  # floor(time / window_s) of the current window
    n_current: Mapped[int]
    n_previous: Mapped[int]
    updated_at: Mapped[float] = mapped_column(Float, index=True)  # Unix time, for the purge


def retry_after_s(
    *, n_previous: int, n_current: int, limit: int, window_s: float, elapsed: float
) -> float:
    """Seconds until one more event fits: the weighted estimate
    ``n_previous * (1 - elapsed / window_s) + n_current`` must drop to ``limit - 1``."""
    if n_current + 1 <= limit:
        if n_previous == 0:
            return 0.0
        fraction = 1.0 - (limit - 1 - n_current) / n_previous
        return max(0.0, fraction * window_s - elapsed)
    # The current window alone is full: wait into the next one, where it becomes the previous.
    fraction = 1.0 - (limit - 1) / n_current
    return (window_s - elapsed) + max(0.0, fraction * window_s)


class RateLimiter(Protocol):
    def hit(self, key: str, limit: int, window_s: float) -> float | None:
        """Count one event for ``key``: None if accepted, else seconds until one would be."""

    def refund(self, key: str, window_s: float) -> None:
        """Take back one event counted in the current window."""

    def reset(self) -> None:
        """Forget every count (tests; an admin clearing a lock-out)."""


_COUNTERS = cast(Table, RateLimitCounter.__table__)


@functools.cache
def _hit_statement(dialect: str) -> Any:
    """The upsert that counts one hit, built once per dialect: its values are bound parameters
    (``key``, ``index``: the current window, ``now``), so each hit only executes it."""
    from sqlalchemy.dialects import postgresql, sqlite

    insert: Any = postgresql.insert if dialect == "postgresql" else sqlite.insert
    row = _COUNTERS.c
    index = bindparam("index", type_=Integer)
    now = bindparam("now", type_=Float)
    return (
        insert(_COUNTERS)
        .values(
            name=bindparam("key"), window_index=index, n_current=1, n_previous=0, updated_at=now
        )
        .on_conflict_do_update(
            index_elements=["name"],
            # Every right-hand side reads the row as it was (SQL's rule for SET).
            set_={
                "n_previous": case(
                    (row.window_index == index, row.n_previous),
                    (row.window_index == index - 1, row.n_current),
                    else_=0,
                ),
                "n_current": case((row.window_index == index, row.n_current + 1), else_=1),
                "window_index": index,
                "updated_at": now,
            },
        )
        .returning(row.n_previous, row.n_current)
    )


_UNCOUNT = (
    update(_COUNTERS)
    .where(_COUNTERS.c.name == bindparam("key"))
    .values(n_current=_COUNTERS.c.n_current - 1)
)


_PURGE = delete(_COUNTERS).where(_COUNTERS.c.updated_at < bindparam("before", type_=Float))


def _no_commit_wait(dbapi_connection: Any, _record: Any) -> None:
    # A count lost in a crash costs nothing; waiting for the WAL flush costs a round trip and
    # a disk flush per hit. Session-wide: this engine's connections only count.
    with dbapi_connection.cursor() as cursor:
        cursor.execute("SET synchronous_commit TO OFF")
    dbapi_connection.commit()


class DatabaseRateLimiter:
    """Counters in ``rate_limit_counters``: one upsert per hit, atomic in one transaction.

    Give it an engine of its own (``create_app`` does): a request holds its session's
    connection while it is counted, and on PostgreSQL this engine's connections do not wait
    for the WAL flush at commit.
    """

    def __init__(self, engine: Engine, clock: Callable[[], float] = time.time) -> None:
        self.engine = engine
        self.clock = clock
        self._n_hits = 0
        self._lock = threading.Lock()
        self._hit = _hit_statement(engine.dialect.name)
        if engine.dialect.name == "postgresql":
            event.listen(engine, "connect", _no_commit_wait)

    def hit(self, key: str, limit: int, window_s: float) -> float | None:
        if limit <= 0:
            return None
        with sqlite_writer(self.engine), driver_connection(self.engine) as connection:
            retry_after = self._count(connection, key, limit, window_s)
            connection.commit()
        return retry_after

    def counts_in(self, connection: DriverConnection) -> bool:
        """Whether :meth:`hit_in` may count on ``connection``: one of the same database."""
        return connection.engine.url == self.engine.url

    def hit_in(
        self, connection: DriverConnection, key: str, limit: int, window_s: float
    ) -> float | None:
        """:meth:`hit` inside the caller's transaction: the count commits with the caller's
        writes (one commit instead of two), or rolls back with them. The caller commits even
        when it then refuses the request, if that refusal is to count."""
        if limit <= 0:
            return None
        return self._count(connection, key, limit, window_s)

    def _count(
        self, connection: DriverConnection, key: str, limit: int, window_s: float
    ) -> float | None:
        now = self.clock()
        index = math.floor(now / window_s)
        elapsed = now - index * window_s
        n_previous, n_current = connection.one(self._hit, {"key": key, "index": index, "now": now})
        estimate = n_previous * (1.0 - elapsed / window_s) + n_current
        if estimate > limit:
            # Refused events do not count; the row stays locked until the commit.
            connection.run(_UNCOUNT, {"key": key})
        self._maybe_purge(connection, now)
        if estimate <= limit:
            return None
        return retry_after_s(
            n_previous=n_previous,
            n_current=n_current - 1,
            limit=limit,
            window_s=window_s,
            elapsed=elapsed,
        )

    def refund(self, key: str, window_s: float) -> None:
        index = math.floor(self.clock() / window_s)
        with self.engine.begin() as connection:
            connection.execute(
                update(RateLimitCounter)
                .where(
                    RateLimitCounter.name == key,
                    RateLimitCounter.window_index == index,
                    RateLimitCounter.n_current > 0,
                )
                .values(n_current=RateLimitCounter.n_current - 1)
            )

    def count(self, key: str) -> int:
        with self.engine.connect() as connection:
            value = connection.scalar(
                select(RateLimitCounter.n_current).where(RateLimitCounter.name == key)
            )
        return int(value or 0)

    def reset(self) -> None:
        with self.engine.begin() as connection:
            connection.execute(delete(RateLimitCounter))

    def _maybe_purge(self, connection: DriverConnection, now: float) -> None:
        # In the hit's own transaction: on SQLite another connection could not write while
        # that transaction holds the write lock.
        with self._lock:
            self._n_hits += 1
            if self._n_hits % _PURGE_EVERY:
                return
        connection.run(_PURGE, {"before": now - _STALE_S})


# KEYS[1]: the counter's hash. ARGV: limit, window_s, now. Same arithmetic as the SQL above.
_REDIS_HIT = """
local limit = tonumber(ARGV[1])
local window = tonumber(ARGV[2])
local now = tonumber(ARGV[3])
local index = math.floor(now / window)
local elapsed = now - index * window
local stored = redis.call('HMGET', KEYS[1], 'w', 'cur', 'prev')
local w, cur, prev = tonumber(stored[1]), tonumber(stored[2]) or 0, tonumber(stored[3]) or 0
if w == index then
elseif w == index - 1 then prev = cur; cur = 0
else prev = 0; cur = 0 end
local accepted = 0
if prev * (1 - elapsed / window) + cur + 1 <= limit then
  cur = cur + 1
  accepted = 1
end
redis.call('HSET', KEYS[1], 'w', index, 'cur', cur, 'prev', prev)
redis.call('EXPIRE', KEYS[1], math.ceil(2 * window) + 1)
return {accepted, prev, cur, tostring(elapsed)}
"""
_REDIS_REFUND = """
local index = math.floor(tonumber(ARGV[2]) / tonumber(ARGV[1]))
if tonumber(redis.call('HGET', KEYS[1], 'w')) == index then
  local cur = tonumber(redis.call('HGET', KEYS[1], 'cur')) or 0
  if cur > 0 then redis.call('HSET', KEYS[1], 'cur', cur - 1) end
end
return 0
"""


class RedisRateLimiter:
    """The same counters in Redis hashes (``motionscribe:rl:<key>``), expiring by themselves."""

    PREFIX = "motionscribe:rl:"

    def __init__(self, url: str, clock: Callable[[], float] = time.time) -> None:
        import redis  # only when configured: the embedded default needs no Redis

        self.client = redis.Redis.from_url(url)
        self.clock = clock
        self._hit = self.client.register_script(_REDIS_HIT)
        self._refund = self.client.register_script(_REDIS_REFUND)

    def hit(self, key: str, limit: int, window_s: float) -> float | None:
        if limit <= 0:
            return None
        accepted, n_previous, n_current, elapsed = self._hit(
            keys=[self.PREFIX + key], args=[limit, window_s, self.clock()]
        )
        if int(accepted):
            return None
        return retry_after_s(
            n_previous=int(n_previous),
            n_current=int(n_current),
            limit=limit,
            window_s=window_s,
            elapsed=float(elapsed),
        )

    def refund(self, key: str, window_s: float) -> None:
        self._refund(keys=[self.PREFIX + key], args=[window_s, self.clock()])

    def reset(self) -> None:
        for key in self.client.scan_iter(match=self.PREFIX + "*"):
            self.client.delete(key)


def make_limiter(*, engine: Engine, redis_url: str | None) -> RateLimiter:
    return RedisRateLimiter(redis_url) if redis_url else DatabaseRateLimiter(engine)


def check(
    limiter: RateLimiter,
    key: str,
    limit: int,
    window_s: float,
    message: str,
    connection: DriverConnection | None = None,
) -> None:
    """Count one event or raise RateLimited with ``message`` and when to try again.

    With ``connection`` (a transaction the caller commits), a database limiter on the same
    database counts inside it; any other limiter counts on its own.
    """
    if (
        connection is not None
        and isinstance(limiter, DatabaseRateLimiter)
        and limiter.counts_in(connection)
    ):
        retry_after = limiter.hit_in(connection, key, limit, window_s)
    else:
        retry_after = limiter.hit(key, limit, window_s)
    if retry_after is not None:
        raise RateLimited(
            f"{message}; try again in {_whole_seconds(retry_after)} s", retry_after=retry_after
        )


# --- the limits the routes apply ----------------------------------------------------------------


@dataclass
class LoginAttempt:
    """Handed to the body of :func:`login_attempt`; call :meth:`succeeded` on the right password."""

    ok: bool = False

    def succeeded(self) -> None:
        self.ok = True


@contextmanager
def login_attempt(
    limiter: RateLimiter, *, name: str, client_ip: str | None, per_minute: int
) -> Iterator[LoginAttempt]:
    """Reserve one sign-in attempt against (name, address) and against the address.

    The attempt is counted before the password is checked (so concurrent guesses cannot all
    slip through) and taken back if it succeeds: only failures use up a budget. Keyed on the
    address as well as the name, so someone hammering a name from one address does not lock
    out its owner signing in from another.
    """
    address = client_ip or "unknown"
    keys = [
        (f"login:addr:{address}", per_minute * LOGIN_IP_FACTOR),
        (f"login:name-addr:{name.strip().lower()}|{address}", per_minute),
    ]
    counted: list[str] = []
    try:
        for key, limit in keys:
            check(limiter, key, limit, 60.0, "too many sign-in attempts")
            counted.append(key)
    except RateLimited:
        for key in counted:
            limiter.refund(key, 60.0)
        raise
    attempt = LoginAttempt()
    try:
        yield attempt
    finally:
        if attempt.ok:
            for key in counted:
                limiter.refund(key, 60.0)


def limit_annotations(
    limiter: RateLimiter,
    *,
    user_id: int,
    role: str,
    per_minute: int,
    connection: DriverConnection | None = None,
) -> None:
    """Count one annotation submission; admins are exempt (bulk imports). ``connection``: as
    for :func:`check`."""
    if role == "admin":
        return
    check(
        limiter,
        f"annotations:user:{user_id}",
        per_minute,
        60.0,
        f"too many sentences submitted: at most {per_minute} per minute",
        connection,
    )


def limit_describe(limiter: RateLimiter, *, user_id: int, per_minute: int) -> None:
    """Count one describe call by a user (each costs a BVH parse and a search)."""
    check(
        limiter,
        f"describe:user:{user_id}",
        per_minute,
        60.0,
        f"too many describe requests: at most {per_minute} per minute",
    )


class Busy(AppError):
    """The server has no room for this now (its budget is spent); try again shortly."""

    status_code = 503
    headers = {"Retry-After": "1"}


class TooLarge(AppError):
    status_code = 413


class DescribeBudget:
    """What describe may hold at once in this process: ``slots`` requests, one per user, and
    ``max_bytes`` of uploads between them. A request takes its share (its declared size, or
    the most it may send) before a byte of its body is read; the next that does not fit is
    refused (429 for the user's second, 503 for the server's budget), not queued."""

    def __init__(self, *, slots: int, max_bytes: int) -> None:
        self.slots = max(1, slots)
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._users: set[int] = set()
        self._bytes = 0

    @property
    def held(self) -> tuple[int, int]:
        """(requests, bytes) held now."""
        with self._lock:
            return len(self._users), self._bytes

    @contextmanager
    def hold(self, *, user_id: int, n_bytes: int) -> Iterator[None]:
        if n_bytes > self.max_bytes:
            raise TooLarge(
                f"the upload of {n_bytes} bytes is larger than the describe budget of "
                f"{self.max_bytes} bytes (MOTIONSCRIBE_DESCRIBE_BUDGET_BYTES)"
            )
        with self._lock:
            if user_id in self._users:
                raise RateLimited(
                    "you have a describe running already: one at a time", retry_after=1.0
                )
            if len(self._users) >= self.slots:
                raise RateLimited(
                    f"the server is busy with {self.slots} describe request(s); try again in 1 s",
                    retry_after=1.0,
                )
            if self._bytes + n_bytes > self.max_bytes:
                raise Busy("the server is reading other describe uploads; try again in 1 s")
            self._users.add(user_id)
            self._bytes += n_bytes
        try:
            yield
        finally:
            with self._lock:
                self._users.discard(user_id)
                self._bytes -= n_bytes
