"""The job queue's interface on SQLite and PostgreSQL: the outbox (a job exists iff its
producer's transaction committed), queueing unless one is pending, and choosing the backend."""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import func, select

from app.db import make_session_factory
from app.errors import InvalidInput
from app.jobs import queue as job_queue
from app.jobs.database import DatabaseQueue
from app.jobs.models import Job


def count_jobs(session_factory, kind: str | None = None) -> int:
    with session_factory() as session:
        query = select(func.count()).select_from(Job)
        if kind is not None:
            query = query.where(Job.kind == kind)
        return int(session.scalar(query) or 0)


def test_enqueue_rolled_back_leaves_no_job(session_factory):
    with session_factory() as session:
        job_id = job_queue.enqueue(session=session, kind="render", payload={"clip_id": 1})
        assert isinstance(job_id, int)  # flushed: it has its id inside the transaction
        session.rollback()
    assert count_jobs(session_factory) == 0
    with session_factory() as session:
        job_queue.enqueue(session=session, kind="render", payload={"clip_id": 1})
        session.commit()
    assert count_jobs(session_factory) == 1


def test_enqueue_refuses_unknown_kind(session_factory):
    with session_factory() as session, pytest.raises(InvalidInput, match="unknown job kind"):
        job_queue.enqueue(session=session, kind="mine", payload={})


def test_enqueue_unless_pending_queues_one_until_it_finishes(session_factory):
    def queue_stats() -> int | None:
        with session_factory() as session:
            job_id = job_queue.enqueue_unless_pending(session=session, kind="stats", payload={})
            session.commit()
            return job_id

    first = queue_stats()
    assert first is not None and queue_stats() is None  # queued: not again
    queue = DatabaseQueue()
    with session_factory() as session:
        assert job_queue.is_pending(session=session, kind="stats")
        claimed = queue.claim(session=session, worker_id="w", lease_s=60)
        assert claimed is not None and claimed.id == first
    assert queue_stats() is None  # running: not again
    with session_factory() as session:
        assert queue.finish(session=session, job=claimed, worker_id="w")
        assert not job_queue.is_pending(session=session, kind="stats")
    assert queue_stats() is not None  # done: a new one
    assert count_jobs(session_factory, "stats") == 2


def test_enqueue_unless_pending_compares_the_named_payload_keys(session_factory):
    def queue(version: int, clip_ids: list[int]) -> int | None:
        with session_factory() as session:
            job_id = job_queue.enqueue_unless_pending(
                session=session,
                kind="uncertainty",
                payload={"model_version": version, "clip_ids": clip_ids},
                same=("model_version",),
            )
            session.commit()
            return job_id

    assert queue(3, [1]) is not None
    assert queue(3, [2]) is None  # same version pending
    assert queue(4, [1]) is not None  # another version
    with session_factory() as session:
        assert job_queue.is_pending(
            session=session, kind="uncertainty", payload={"model_version": 4}
        )
        assert not job_queue.is_pending(
            session=session, kind="uncertainty", payload={"model_version": 5}
        )
        with pytest.raises(InvalidInput, match="no run_id to compare"):
            job_queue.enqueue_unless_pending(
                session=session, kind="train", payload={}, same=("run_id",)
            )


def test_enqueue_unless_pending_racing_producers_queue_once(session_factory):
    # Producers take turns until they commit: of several at once, one queues.
    n = 4
    barrier = threading.Barrier(n)
    results: list[int | None] = []
    errors: list[BaseException] = []

    def producer() -> None:
        try:
            with session_factory() as session:
                barrier.wait()
                results.append(
                    job_queue.enqueue_unless_pending(session=session, kind="stats", payload={})
                )
                session.commit()
        except BaseException as e:  # reported below
            errors.append(e)

    threads = [threading.Thread(target=producer) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    assert sum(r is not None for r in results) == 1, results
    assert count_jobs(session_factory, "stats") == 1


def test_get_queue_chooses_by_name(database_url):
    assert job_queue.get_queue("database", database_url).name == "database"
    with pytest.raises(ValueError, match="unknown job_queue 'carrier-pigeon'"):
        job_queue.get_queue("carrier-pigeon", database_url)


def test_sessions_carry_the_queue_bound_to_their_factory(app):
    factory = make_session_factory(app.state.engine)
    assert job_queue.bound(factory).name == "database"  # unbound: the table
    queue = DatabaseQueue()
    job_queue.bind(factory, queue)
    with factory() as session:
        assert job_queue.queue_of(session) is queue
    assert job_queue.bound(factory) is queue
