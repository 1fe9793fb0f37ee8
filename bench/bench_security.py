"""What the hardening costs, and what it saves (issue 8), on SQLite and PostgreSQL.

1. Authenticating one request: the server-side session lookup (one indexed SELECT of
   ``user_sessions`` joined to ``users``) against the bearer-token lookup it sits beside
   (baseline: SHA-256 digest + indexed SELECT of ``api_tokens``), per request, in-process.
2. A rate-limit hit: the atomic upsert of ``rate_limit_counters`` (DatabaseRateLimiter).
3. Refusing the 100,000-joint BVH of the issue with the default limits, against parsing it
   without limits (what every describe and upload did before), and against an ordinary 10 s
   walk (baseline).

    python bench/bench_security.py [--repeat 2000] [--postgres postgresql+psycopg://...]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.config import Settings  # noqa: E402
from app.db import make_engine, make_session_factory  # noqa: E402
from app.demo.synthetic import make_clip  # noqa: E402
from app.migrate import upgrade  # noqa: E402
from app.motion.bvh import BVHParseError, parse_bvh  # noqa: E402
from app.ratelimit import DatabaseRateLimiter  # noqa: E402
from app.users import service as user_service  # noqa: E402
from app.users import sessions as session_service  # noqa: E402

DEFAULT_POSTGRES = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def flat_joints_bvh(n_joints: int) -> bytes:
    lines = ["HIERARCHY", "ROOT Hips", "{", "  OFFSET 0 0 0"]
    lines.append("  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
    for i in range(n_joints):
        lines += [f"  JOINT j{i}", "  {", "    OFFSET 0 1 0"]
        lines += ["    CHANNELS 3 Zrotation Xrotation Yrotation"]
        lines += ["    End Site", "    {", "      OFFSET 0 1 0", "    }", "  }"]
    lines += ["}", "MOTION", "Frames: 2", "Frame Time: 0.033333"]
    row = " ".join(["0"] * (6 + 3 * n_joints))
    return ("\n".join(lines + [row, row]) + "\n").encode()


def per_call_ms(fn, repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        fn()
        times.append((time.perf_counter() - started) * 1000)
    times.sort()
    return statistics.median(times), times[int(0.99 * (len(times) - 1))]


def auth_rows(url: str, repeat: int) -> list[tuple[str, str, float, float, float]]:
    upgrade(url)
    engine = make_engine(url)
    factory = make_session_factory(engine)
    with factory() as session:
        name = f"bench-{time.time_ns()}"
        user = user_service.create(session=session, name=name, role="annotator")
        token = user_service.issue_token(session=session, user=user)
        _row, secret = session_service.create(session=session, user=user, max_age_s=3600)

    def by_token() -> None:
        with factory() as session:
            assert user_service.user_for_token(session=session, token=token) is not None

    def by_session() -> None:
        with factory() as session:
            assert session_service.lookup(session=session, secret=secret) is not None

    limiter = DatabaseRateLimiter(engine)

    def rate_hit() -> None:
        limiter.hit(f"bench:{name}", 10**9, 60.0)

    backend = engine.dialect.name
    base50, base99 = per_call_ms(by_token, repeat)
    rows = [(backend, "bearer token lookup (baseline)", base50, base99, 1.0)]
    for label, fn in [("session lookup", by_session), ("rate-limit hit (upsert)", rate_hit)]:
        p50, p99 = per_call_ms(fn, repeat)
        rows.append((backend, label, p50, p99, p50 / base50))
    engine.dispose()
    return rows


def parse_rows(settings: Settings) -> list[tuple[str, str, float, float, float]]:
    walk = make_clip("walk", rng=np.random.default_rng(0), duration_s=10.0).encode()
    huge = flat_joints_bvh(100_000)
    base50, base99 = per_call_ms(lambda: parse_bvh(walk), 20)

    def refused() -> None:
        try:
            parse_bvh(huge, settings.bvh_limits)
        except BVHParseError:
            return
        raise AssertionError("the 100,000-joint file was not refused")

    rows = [("-", "parse a 10 s walk (baseline)", base50, base99, 1.0)]
    p50, p99 = per_call_ms(refused, 20)
    rows.append(("-", f"refuse 100,000 joints ({len(huge) / 1e6:.1f} MB), limits", p50, p99, 0))
    unlimited50, _ = per_call_ms(lambda: parse_bvh(huge), 1)
    rows.append(("-", "parse 100,000 joints without limits", unlimited50, unlimited50, 0))
    return [(b, label, a, c, a / base50) for b, label, a, c, _ in rows]


def fresh_postgres(admin_url: str):  # type: ignore[no-untyped-def]
    """A throw-away database on the server of ``admin_url``: (url, drop)."""
    import uuid

    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    name = f"motionscribe_bench_{uuid.uuid4().hex[:8]}"
    admin = create_engine(make_url(admin_url), isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(f'CREATE DATABASE "{name}"'))

    def drop() -> None:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()

    return make_url(admin_url).set(database=name).render_as_string(hide_password=False), drop


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=2000)
    parser.add_argument("--postgres", default=DEFAULT_POSTGRES, help="'' to skip PostgreSQL")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        rows += auth_rows(f"sqlite:///{tmp}/bench.db", args.repeat)
        if args.postgres:
            url, drop = fresh_postgres(args.postgres)
            try:
                rows += auth_rows(url, args.repeat)
            finally:
                drop()
        rows += parse_rows(Settings(data_dir=Path(tmp)))
    import os

    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| backend | what | p50 ms | p99 ms | p50 / baseline |\n|---|---|---|---|---|")
    for backend, label, p50, p99, ratio in rows:
        print(f"| {backend} | {label} | {p50:.3f} | {p99:.3f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
