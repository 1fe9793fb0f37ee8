"""The job queue's interface on SQLite and PostgreSQL: the outbox (a job exists iff its
producer's transaction committed), queueing unless one is pending, choosing the backend, and the
``notify`` backend's wake-up on PostgreSQL (a real listening connection and a real worker)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import psycopg
import pytest
from sqlalchemy import func, select, text
from sqlalchemy.engine import make_url

from app.db import make_session_factory
from app.errors import InvalidInput
from app.jobs import queue as job_queue
from app.jobs.database import DatabaseQueue
from app.jobs.models import Job
from app.jobs.pg_notify import CHANNEL, NotifyQueue
from tests.utils import REPO_ROOT
from worker.main import Worker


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
    postgres = database_url.startswith("postgresql")
    notify = job_queue.get_queue("notify", database_url)
    assert notify.name == ("notify" if postgres else "database")  # SQLite polls
    notify.close()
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


# --- notify: LISTEN/NOTIFY on PostgreSQL ----------------------------------------------------------


def psycopg_url(database_url: str) -> str:
    return make_url(database_url).set(drivername="postgresql").render_as_string(False)


@pytest.fixture()
def notify_queue(app, database_url):
    if not database_url.startswith("postgresql"):
        pytest.skip("LISTEN/NOTIFY is PostgreSQL's")
    queue = NotifyQueue(database_url)
    yield queue
    queue.close()


@pytest.fixture()
def notify_sessions(app, notify_queue):
    return job_queue.bind(make_session_factory(app.state.engine), notify_queue)


@pytest.fixture()
def observer(database_url):
    """A connection of the test's own listening on the queue's channel."""
    with psycopg.connect(psycopg_url(database_url), autocommit=True) as connection:
        connection.execute(f"LISTEN {CHANNEL}")
        yield connection


def heard(connection, timeout_s: float) -> list[str]:
    return [n.payload for n in connection.notifies(timeout=timeout_s)]


def test_notify_outbox_rolled_back_sends_nothing_committed_wakes_a_worker(
    notify_sessions, settings, observer
):
    claimed: list[tuple[int, float]] = []
    worker = Worker(
        session_factory=notify_sessions,
        settings=settings.model_copy(update={"worker_poll_s": 30.0}),  # a poll would be too late
        functions={"render": lambda session, job: claimed.append((job.id, time.monotonic()))},
        arguments={},
    )
    assert worker.queue.name == "notify"  # the one bound to the factory
    thread = threading.Thread(target=worker.run)
    thread.start()
    try:
        time.sleep(0.5)  # listening and idle now, for up to 30 s
        with notify_sessions() as session:
            job_queue.enqueue(session=session, kind="render", payload={"clip_id": 1})
            session.rollback()
        assert heard(observer, 0.5) == []  # nothing was committed, nobody was told
        assert count_jobs(notify_sessions) == 0 and claimed == []

        with notify_sessions() as session:
            job_id = job_queue.enqueue(session=session, kind="render", payload={"clip_id": 2})
            assert heard(observer, 0.2) == []  # not before the commit
            committed = time.monotonic()
            session.commit()
        assert heard(observer, 5.0) == ["render"]
        deadline = time.monotonic() + 5.0
        while not claimed and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [i for i, _ in claimed] == [job_id]
        latency = claimed[0][1] - committed
        print(f"enqueue commit -> claimed: {latency * 1000:.1f} ms (poll every 30 s)")
        assert latency < 5.0
    finally:
        worker.request_stop()
        thread.join(10)
    assert not thread.is_alive()  # the wait saw the stop within its slice


def test_notify_enqueue_unless_pending_notifies_only_what_it_queued(notify_sessions, observer):
    for _ in range(2):
        with notify_sessions() as session:
            job_queue.enqueue_unless_pending(session=session, kind="stats", payload={})
            session.commit()
    assert heard(observer, 0.5) == ["stats"]  # the second found one pending: no job, no word


def test_notify_listener_lost_falls_back_to_polling_then_listens_again(
    notify_queue, notify_sessions, database_url
):
    stop = threading.Event()
    started = time.monotonic()
    notify_queue.wait(timeout_s=5.0, stop=stop)
    assert time.monotonic() - started < 1.0  # a new listener: the caller claims again at once
    with notify_sessions() as session:  # the server drops the listening connection
        session.execute(
            text(
                "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                "WHERE datname = current_database() AND query = :listen"
            ),
            {"listen": f"LISTEN {CHANNEL}"},
        )
        session.commit()
    started = time.monotonic()
    notify_queue.wait(timeout_s=0.5, stop=stop)  # the failure is noticed: it polls
    assert 0.4 < time.monotonic() - started < 2.0
    notify_queue.wait(timeout_s=5.0, stop=stop)  # listening again: returns at once
    with notify_sessions() as session:
        job_queue.enqueue(session=session, kind="render", payload={"clip_id": 3})
        session.commit()
    started = time.monotonic()
    notify_queue.wait(timeout_s=5.0, stop=stop)
    assert time.monotonic() - started < 1.0  # woken by the job, not by the timeout


def test_notify_worker_process_claims_a_committed_job_before_its_poll(
    notify_sessions, settings, database_url, tmp_path
):
    log = tmp_path / "worker.log"
    env = {
        **os.environ,
        "MOTIONSCRIBE_DATA_DIR": str(settings.data_dir),
        "DATABASE_URL": database_url,
        "MOTIONSCRIBE_JOB_QUEUE": "notify",
        "MOTIONSCRIBE_WORKER_POLL_S": "60",
    }
    with log.open("ab") as out:
        worker = subprocess.Popen(
            [sys.executable, "-m", "worker.main"],
            cwd=REPO_ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        deadline = time.monotonic() + 30
        while "started" not in log.read_text():
            assert time.monotonic() < deadline and worker.poll() is None, log.read_text()
            time.sleep(0.05)
        time.sleep(1.0)  # past its first claim: idle and listening, for up to 60 s
        with notify_sessions() as session:
            job_id = job_queue.enqueue(session=session, kind="stats", payload={})
            session.commit()
        committed = time.monotonic()
        while True:
            with notify_sessions() as session:
                status = session.get(Job, job_id).status
            if status == "succeeded" or time.monotonic() - committed > 20:
                break
            time.sleep(0.05)
        assert status == "succeeded", log.read_text()
        print(f"committed -> succeeded: {time.monotonic() - committed:.2f} s (poll 60 s)")
        worker.send_signal(signal.SIGTERM)
        assert worker.wait(15) == 0
    finally:
        if worker.poll() is None:
            worker.kill()
    output = log.read_text()
    assert "queue notify, poll 60.0 s" in output, output
    assert f"job {job_id} stats -: succeeded" in output, output
