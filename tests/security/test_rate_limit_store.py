"""The rate limits hold across web processes (serve --workers runs several): counts live in the
database, or in Redis when MOTIONSCRIBE_REDIS_URL is set, never in one process's memory."""

from __future__ import annotations

import os

import pytest
from sqlalchemy import create_engine

from app.ratelimit import DatabaseRateLimiter, RedisRateLimiter

REDIS_URL = os.environ.get("MOTIONSCRIBE_TEST_REDIS_URL", "redis://127.0.0.1:6379/15")


def test_two_processes_share_one_budget(app, database_url):
    """Two limiters on two engines (two processes' connection pools) see one count."""
    other = create_engine(database_url)
    first = DatabaseRateLimiter(app.state.engine, clock=lambda: 6000.0)
    second = DatabaseRateLimiter(other, clock=lambda: 6000.0)
    try:
        accepted = [limiter.hit("user:1", 5, 60) is None for limiter in [first, second] * 4]
        assert accepted == [True] * 5 + [False] * 3
        first.refund("user:1", 60)
        assert second.hit("user:1", 5, 60) is None
    finally:
        other.dispose()


@pytest.fixture()
def redis_limiter():
    import redis

    try:
        redis.Redis.from_url(REDIS_URL, socket_connect_timeout=1).ping()
    except redis.RedisError:
        if os.environ.get("CI"):
            pytest.fail(f"Redis not reachable at {REDIS_URL} (set MOTIONSCRIBE_TEST_REDIS_URL)")
        pytest.skip(f"Redis not reachable at {REDIS_URL}")
    now = [6000.0]
    limiter = RedisRateLimiter(REDIS_URL, clock=lambda: now[0])
    limiter.reset()
    yield limiter, now
    limiter.reset()


def test_redis_limiter_counts_like_the_database_one(redis_limiter, app):
    limiter, now = redis_limiter
    database = DatabaseRateLimiter(app.state.engine, clock=lambda: now[0])
    for store in (limiter, database):
        now[0] = 6000.0
        results = [store.hit("k", 3, 60) for _ in range(4)]
        assert results[:3] == [None] * 3 and results[3] is not None
        retry_after = results[3]
        store.refund("k", 60)
        assert store.hit("k", 3, 60) is None
        now[0] = 6180.0  # two windows later: everything has aged out
        assert store.hit("k", 3, 60) is None
        assert retry_after == pytest.approx(60 + 60 * (1 - 2 / 3))


def test_redis_store_serves_the_app(app, settings, redis_limiter, session_factory):
    """With MOTIONSCRIBE_REDIS_URL the sign-in limit is counted in Redis."""
    from fastapi.testclient import TestClient

    from app.main import close_app, create_app
    from tests.utils import make_user

    make_user(session_factory, "annotator", name="ann")
    strict = settings.model_copy(update={"redis_url": REDIS_URL, "login_per_minute": 2})
    redis_app = create_app(strict, migrate=False)
    assert isinstance(redis_app.state.rate_limiter, RedisRateLimiter)
    with TestClient(redis_app) as client:
        for _ in range(2):
            wrong = client.post("/api/v1/auth/login", json={"name": "ann", "password": "nope"})
            assert wrong.status_code == 401
        refused = client.post("/api/v1/auth/login", json={"name": "ann", "password": "x" * 8})
        assert refused.status_code == 429, refused.text
    close_app(redis_app)


def test_limiter_answers_while_every_session_connection_is_in_use(app):
    """Each request holds its session's connection when the limiter counts it: on the sessions'
    own pool, a crowd of concurrent submissions left none free and every one waited 30 s."""
    import threading

    pool = app.state.engine.pool
    held = [app.state.engine.connect() for _ in range(pool.size() + pool._max_overflow)]
    answered = threading.Event()

    def hit() -> None:
        app.state.rate_limiter.hit("annotations:user:1", 10, 60)
        answered.set()

    thread = threading.Thread(target=hit, daemon=True)
    try:
        thread.start()
        assert answered.wait(10), "the limiter waited for a connection the requests hold"
    finally:
        for connection in held:
            connection.close()
        thread.join(40)
