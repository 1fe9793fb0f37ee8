"""The stack's floor: what FastAPI + pydantic + one INSERT and COMMIT can do on this machine.

The baseline ``bench/bench_annotators.py`` measures ``motionscribe serve`` against, in the same
run and with the same client script. Exactly issue 12's first row, nothing more:

- FastAPI, one sync route ``POST /api/v1/clips/{clip_id}/annotations`` (run in the threadpool,
  like the application's), its body validated by a pydantic model with the same fields;
- the bearer token looked up by its SHA-256 in a ``tokens`` table;
- one ``INSERT`` and ``COMMIT``: ``sqlite3`` in WAL mode (``synchronous=NORMAL``, as the
  application's engine sets it), or PostgreSQL with ``psycopg`` (a small connection pool);
- served by uvicorn with the application's options (one process, no access log) on the same
  HTTP parser and event loop as ``serve`` (``app.http_stack.http_stack``: ``--http``, ``--loop``).

No quality checks, no rate limit, no ORM, no middleware: the difference to ``serve`` is what the
application adds on top of the stack.

    python bench/floor_server.py --database sqlite:////tmp/floor.db --tokens tokens.txt --port 8001
    python bench/floor_server.py --database postgresql://postgres@127.0.0.1:5432/floor ...
"""

from __future__ import annotations

import argparse
import hashlib
import queue
import socket
import sqlite3
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import uvicorn
from fastapi import FastAPI, Header, HTTPException
from pydantic import BaseModel, Field

from app.http_stack import AUTO, EVENT_LOOPS, HTTP_PARSERS, http_stack

SCHEMA_SQLITE = """
CREATE TABLE IF NOT EXISTS tokens (sha256 TEXT PRIMARY KEY, user_id INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS annotations (
    id INTEGER PRIMARY KEY, clip_id INTEGER NOT NULL, annotator_id INTEGER NOT NULL,
    time_s REAL NOT NULL, subject TEXT NOT NULL, sentence TEXT NOT NULL, created_at TEXT NOT NULL
);
"""
SCHEMA_POSTGRESQL = """
CREATE TABLE IF NOT EXISTS tokens (sha256 TEXT PRIMARY KEY, user_id INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS annotations (
    id SERIAL PRIMARY KEY, clip_id INTEGER NOT NULL, annotator_id INTEGER NOT NULL,
    time_s DOUBLE PRECISION NOT NULL, subject TEXT NOT NULL, sentence TEXT NOT NULL,
    created_at TIMESTAMPTZ NOT NULL
);
"""


class AnnotationIn(BaseModel):
    time_s: float = Field(ge=0)
    subject: str = Field(min_length=1, max_length=64)
    sentence: str = Field(min_length=1, max_length=1000)


class AnnotationOut(BaseModel):
    id: int
    clip_id: int
    annotator_id: int
    time_s: float
    subject: str
    sentence: str
    created_at: datetime


def digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


Connect = Callable[[], Any]


class Pool:
    """Connections handed out one per request; at most ``size`` open."""

    def __init__(self, connect: Connect, size: int) -> None:
        self._connect = connect
        self._free: queue.LifoQueue[Any] = queue.LifoQueue()
        self._slots = threading.BoundedSemaphore(size)

    @contextmanager
    def connection(self) -> Iterator[Any]:
        self._slots.acquire()
        try:
            try:
                connection = self._free.get_nowait()
            except queue.Empty:
                connection = self._connect()
            try:
                yield connection
            except BaseException:
                connection.rollback()
                raise
            self._free.put(connection)
        finally:
            self._slots.release()


def sqlite_connect(path: str) -> Connect:
    def connect() -> sqlite3.Connection:
        connection = sqlite3.connect(path, timeout=30, check_same_thread=False)
        connection.execute("PRAGMA journal_mode=WAL")
        connection.execute("PRAGMA synchronous=NORMAL")
        connection.execute("PRAGMA busy_timeout=30000")
        return connection

    return connect


def postgresql_connect(url: str) -> Connect:
    import psycopg

    def connect() -> Any:
        return psycopg.connect(url)

    return connect


def create_floor_app(database: str, tokens: list[str], pool_size: int = 15) -> FastAPI:
    if database.startswith("sqlite:///"):
        path = database.removeprefix("sqlite:///")
        connect = sqlite_connect(path)
        placeholder, schema = "?", SCHEMA_SQLITE
    else:
        connect = postgresql_connect(database.replace("postgresql+psycopg://", "postgresql://"))
        placeholder, schema = "%s", SCHEMA_POSTGRESQL
    setup = connect()
    for statement in filter(str.strip, schema.split(";")):
        setup.execute(statement)
    for user_id, token in enumerate(tokens, start=1):
        setup.execute(
            f"INSERT INTO tokens (sha256, user_id) VALUES ({placeholder}, {placeholder}) "
            "ON CONFLICT DO NOTHING",
            (digest(token), user_id),
        )
    setup.commit()
    setup.close()
    pool = Pool(connect, pool_size)
    p = placeholder
    lookup = f"SELECT user_id FROM tokens WHERE sha256 = {p}"
    insert = (
        "INSERT INTO annotations (clip_id, annotator_id, time_s, subject, sentence, created_at) "
        f"VALUES ({p}, {p}, {p}, {p}, {p}, {p}) RETURNING id"
    )
    app = FastAPI()

    @app.post("/api/v1/clips/{clip_id}/annotations", status_code=201)
    def create(
        clip_id: int,
        body: AnnotationIn,
        authorization: Annotated[str, Header()] = "",
    ) -> AnnotationOut:
        scheme, _, token = authorization.partition(" ")
        if scheme.lower() != "bearer" or not token:
            raise HTTPException(401, "send a bearer token")
        created = datetime.now(UTC)
        with pool.connection() as connection:
            found = connection.execute(lookup, (digest(token.strip()),)).fetchone()
            if found is None:
                connection.rollback()
                raise HTTPException(401, "invalid token")
            values = (clip_id, found[0], body.time_s, body.subject, body.sentence, created)
            (new_id,) = connection.execute(insert, values).fetchone()
            connection.commit()
        return AnnotationOut(
            id=new_id,
            clip_id=clip_id,
            annotator_id=found[0],
            time_s=body.time_s,
            subject=body.subject,
            sentence=body.sentence,
            created_at=created,
        )

    @app.get("/healthz")
    def healthz() -> dict[str, str]:
        return {"status": "ok"}

    return app


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--database", required=True, help="sqlite:///PATH or postgresql://...")
    parser.add_argument("--tokens", type=Path, required=True, help="a file, one token a line")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--http", choices=sorted(HTTP_PARSERS), default=AUTO)
    parser.add_argument("--loop", choices=sorted(EVENT_LOOPS), default=AUTO)
    args = parser.parse_args()
    stack = http_stack(args.http, args.loop)
    tokens = [t for t in args.tokens.read_text().split() if t]
    app = create_floor_app(args.database, tokens)
    # The socket as serve makes it (IPPROTO_TCP, so asyncio turns Nagle off).
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((args.host, args.port))
    sock.listen(2048)
    config = uvicorn.Config(
        app,
        host=args.host,
        port=args.port,
        log_config=None,
        access_log=False,
        server_header=False,
        http=stack.http,
        loop=stack.loop,
    )
    # Read by bench_annotators.py, which prints the stack each server ran on.
    print(f"listening on http://{args.host}:{args.port} ({stack})", flush=True)
    uvicorn.Server(config).run(sockets=[sock])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
