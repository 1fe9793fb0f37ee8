"""The job queue and the worker, on SQLite and PostgreSQL: leases, retries, concurrent claims,
the render job on a clip row, and one real worker process killed mid-job."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from sqlalchemy import select

from app.clips import service as clip_service
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.errors import InvalidInput
from app.jobs.database import DatabaseQueue
from app.jobs.models import Job
from tests.utils import REPO_ROOT
from tests.utils.media import probe
from worker import jobs
from worker.main import Worker


def upload(session_factory, settings, data: bytes, name: str = "clip.bvh") -> tuple[int, int]:
    """A clip row (and its render job) through the upload service: (clip id, job id)."""
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename=name,
            data=data,
            uploaded_by=None,
        )
        job_id = session.scalar(
            select(Job.id).where(Job.kind == "render").order_by(Job.id.desc()).limit(1)
        )
        return clip.id, int(job_id)


QUEUE = DatabaseQueue()  # the rules of the jobs table, which every database backend keeps


def add_jobs(session_factory, n: int, kind: str = "render", max_attempts: int = 3) -> list[int]:
    with session_factory() as session:
        added = [
            QUEUE.enqueue(
                session=session, kind=kind, payload={"clip_id": i}, max_attempts=max_attempts
            )
            for i in range(n)
        ]
        session.commit()
        return added


def get_job(session_factory, job_id: int) -> Job:
    with session_factory() as session:
        job = session.get(Job, job_id)
        assert job is not None
        return job


def get_clip(session_factory, clip_id: int) -> Clip:
    with session_factory() as session:
        clip = session.get(Clip, clip_id)
        assert clip is not None
        return clip


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def media_files(settings) -> list[str]:
    root = settings.media_dir
    return sorted(
        str(p.relative_to(root))
        for p in root.rglob("*")
        if p.is_file() and p.parent != root / "clips"
    )


# --- the render job on a clip row ----------------------------------------------------------


def test_render_job_updates_clip_synthetic(session_factory, settings, rng):
    clip_id, job_id = upload(session_factory, settings, make_clip("jump", rng=rng).encode())
    with session_factory() as session:
        jobs.render(session, session.get(Job, job_id), media_dir=settings.media_dir)
    clip = get_clip(session_factory, clip_id)
    assert clip.render_status == "ready" and clip.render_error is None
    assert clip.video_path == f"videos/{clip_id}.mp4"
    assert clip.poster_path == f"posters/{clip_id}.png"
    info = probe(settings.media_dir / clip.video_path)
    assert str(info["video"]).startswith("h264") and info["size"] == (640, 360)
    assert abs(int(info["frames"]) - round(clip.duration_s * 30)) <= 1
    with Image.open(settings.media_dir / clip.poster_path) as poster:
        assert poster.size == (640, 360)


@pytest.mark.shared_data
def test_render_job_updates_clip_bandai(session_factory, settings, shared_data):
    data = (shared_data / "bandai-1" / "dataset-1_kick_normal_001.bvh").read_bytes()
    clip_id, job_id = upload(session_factory, settings, data, name="kick.bvh")
    with session_factory() as session:
        jobs.render(session, session.get(Job, job_id), media_dir=settings.media_dir)
    clip = get_clip(session_factory, clip_id)
    assert clip.render_status == "ready" and clip.rig == "bandai"
    info = probe(settings.media_dir / clip.video_path)
    assert str(info["video"]).startswith("h264") and "yuv420p" in str(info["video"])
    assert abs(int(info["frames"]) - clip.n_frames) <= 1  # a 30 fps clip keeps its frames
    assert media_files(settings) == [clip.poster_path, clip.video_path]


def test_render_job_failure_marks_clip_and_leaves_no_file(session_factory, settings, rng):
    clip_id, job_id = upload(session_factory, settings, make_clip("bow", rng=rng).encode())
    clip = get_clip(session_factory, clip_id)
    (settings.media_dir / clip.bvh_path).write_text("HIERARCHY\nROOT Hips\n{\n")  # broken
    with session_factory() as session:
        with pytest.raises(InvalidInput, match="not a valid BVH file: line 3"):
            jobs.render(session, session.get(Job, job_id), media_dir=settings.media_dir)
    clip = get_clip(session_factory, clip_id)
    # The render error says what the reader says, as an upload's 422 would.
    assert clip.render_status == "failed"
    assert "not a valid BVH file: line 3" in (clip.render_error or "")
    assert clip.video_path is None and clip.poster_path is None
    assert media_files(settings) == []


def test_render_job_of_deleted_clip_does_nothing(session_factory, settings, rng):
    clip_id, job_id = upload(session_factory, settings, make_clip("bow", rng=rng).encode())
    with session_factory() as session:
        clip_service.delete(session=session, media_dir=settings.media_dir, clip_id=clip_id)
        jobs.render(session, session.get(Job, job_id), media_dir=settings.media_dir)
    assert media_files(settings) == []


# --- queue rules ---------------------------------------------------------------------------


def test_claim_expired_lease_reclaimed_by_other_worker(session_factory):
    (job_id,) = add_jobs(session_factory, 1)
    with session_factory() as session:
        a = QUEUE.claim(session=session, worker_id="A", lease_s=0.3)
        assert a is not None and a.id == job_id and a.attempts == 1
        assert QUEUE.claim(session=session, worker_id="B", lease_s=60) is None  # leased
    time.sleep(0.4)
    with session_factory() as session:
        b = QUEUE.claim(session=session, worker_id="B", lease_s=60)
        assert b is not None and b.id == job_id and b.attempts == 2
        row = session.get(Job, job_id, populate_existing=True)
        assert (row.attempts, row.locked_by, row.status) == (2, "B", "running")
        # A woke up: it can neither renew nor finish a job that is B's now.
        assert not QUEUE.renew_lease(session=session, job=a, worker_id="A", lease_s=60)
        assert not QUEUE.finish(session=session, job=a, worker_id="A")
        assert QUEUE.finish(session=session, job=b, worker_id="B")
    job = get_job(session_factory, job_id)
    assert (job.status, job.attempts, job.locked_by) == ("succeeded", 2, "B")


def test_job_failing_max_attempts_ends_failed(session_factory, settings):
    (job_id,) = add_jobs(session_factory, 1, max_attempts=5)
    calls = []

    def broken(session, job, **_):
        calls.append(job.attempts)
        raise RuntimeError(f"boom on attempt {job.attempts}")

    worker = Worker(
        session_factory=session_factory,
        settings=settings.model_copy(update={"job_max_attempts": 2}),  # the setting wins
        functions={"render": broken},
        arguments={},
        retry_base_s=0.0,
    )
    assert worker.run_once()
    assert get_job(session_factory, job_id).status == "queued"
    assert worker.run_once()
    assert not worker.run_once()  # nothing left to claim
    job = get_job(session_factory, job_id)
    assert calls == [1, 2]
    assert (job.status, job.attempts) == ("failed", 2)
    assert "RuntimeError: boom on attempt 2" in (job.last_error or "")
    assert job.finished_at is not None and job.lease_until is None


def test_claim_fails_job_whose_last_attempt_died(session_factory):
    (job_id,) = add_jobs(session_factory, 1, max_attempts=1)
    with session_factory() as session:
        assert QUEUE.claim(session=session, worker_id="A", lease_s=0.1) is not None
    time.sleep(0.2)  # A died: its lease runs out on its one and only attempt
    with session_factory() as session:
        assert QUEUE.claim(session=session, worker_id="B", lease_s=60) is None
    job = get_job(session_factory, job_id)
    assert (job.status, job.attempts) == ("failed", 1)
    assert "lease expired on the last attempt" in (job.last_error or "")


def test_worker_renews_lease_while_job_runs(session_factory, settings):
    (job_id,) = add_jobs(session_factory, 1)
    lease_s = 1.0  # renewed every third of it; wide enough for a loaded machine's scheduling
    stolen, leases = [], set()

    def slow(session, job, **_):
        # Longer than three leases: without the heartbeat, B would take the job over.
        end = time.monotonic() + 3.5 * lease_s
        while time.monotonic() < end:
            with session_factory() as other:
                stolen.append(QUEUE.claim(session=other, worker_id="B", lease_s=60))
                leases.add(other.get(Job, job_id).lease_until)
            time.sleep(0.1)

    worker = Worker(
        session_factory=session_factory,
        settings=settings.model_copy(update={"job_lease_s": lease_s}),
        functions={"render": slow},
        arguments={},
        worker_id="A",
    )
    assert worker.run_once()
    assert len(stolen) >= 10 and all(s is None for s in stolen)
    assert len(leases) >= 4, leases  # the claim's lease and at least three renewals
    job = get_job(session_factory, job_id)
    assert (job.status, job.attempts, job.locked_by) == ("succeeded", 1, "A")


def test_worker_shutdown_releases_running_job(session_factory, settings):
    (job_id,) = add_jobs(session_factory, 1)
    started, release = threading.Event(), threading.Event()

    def stuck(session, job, **_):
        started.set()
        release.wait(10)

    worker = Worker(
        session_factory=session_factory,
        settings=settings,
        functions={"render": stuck},
        arguments={},
        shutdown_grace_s=0.2,
    )
    stopper = threading.Thread(target=lambda: started.wait(10) and worker.request_stop())
    stopper.start()
    try:
        assert worker.run_once()
    finally:
        release.set()
        stopper.join()
    assert worker.abandoned_thread is not None
    job = get_job(session_factory, job_id)
    assert (job.status, job.attempts, job.locked_by) == ("queued", 0, None)


def test_concurrent_claims_take_each_job_once(session_factory):
    ids = add_jobs(session_factory, 80)
    claimed: list[tuple[str, int]] = []
    errors: list[BaseException] = []
    barrier = threading.Barrier(4)

    def claimer(name: str) -> None:
        try:
            barrier.wait()
            with session_factory() as session:
                while (job := QUEUE.claim(session=session, worker_id=name, lease_s=60)) is not None:
                    claimed.append((name, job.id))
        except BaseException as e:  # reported below; a thread's exception is otherwise lost
            errors.append(e)

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    assert sorted(job_id for _, job_id in claimed) == sorted(ids)  # all claimed, none twice
    assert len({name for name, _ in claimed}) > 1  # the claimers really overlapped
    with session_factory() as session:
        rows = session.scalars(select(Job).where(Job.id.in_(ids))).all()
        owner = {job_id: name for name, job_id in claimed}
        assert all(j.attempts == 1 and j.locked_by == owner[j.id] for j in rows)


def test_train_job_dispatches_to_training_runs(session_factory, settings):
    with session_factory() as session:
        QUEUE.enqueue(session=session, kind="train", payload={"run_id": 999_999})
        session.commit()
    worker = Worker(
        session_factory=session_factory,
        settings=settings.model_copy(update={"job_max_attempts": 1}),
    )
    assert worker.run_once()
    with session_factory() as session:
        job = session.scalars(select(Job).where(Job.kind == "train")).one()
    assert job.status == "failed"
    assert "training run 999999 not found" in (job.last_error or "")


# --- one real worker process, killed mid-job -------------------------------------------------


def start_worker(env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "worker.main"],
            cwd=REPO_ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )


def test_worker_killed_mid_job_is_finished_by_another(
    session_factory, settings, database_url, tmp_path
):
    # A 30 s clip renders for a few seconds: long enough to be killed in the middle.
    data = make_clip("walk", rng=np.random.default_rng(7), duration_s=30.0).encode()
    clip_id, job_id = upload(session_factory, settings, data)
    env = {
        **os.environ,
        "MOTIONSCRIBE_DATA_DIR": str(settings.data_dir),
        "DATABASE_URL": database_url,
        "MOTIONSCRIBE_JOB_LEASE_S": "2",
        "MOTIONSCRIBE_WORKER_POLL_S": "0.1",
    }
    logs = [tmp_path / "worker-1.log", tmp_path / "worker-2.log"]
    first = start_worker(env, logs[0])
    try:
        wait_until(
            lambda: get_clip(session_factory, clip_id).render_status == "rendering",
            timeout=30,
            what="the first worker to start rendering",
        )
        job = get_job(session_factory, job_id)
        assert job.locked_by is not None and job.locked_by.endswith(f":{first.pid}")
        first.kill()  # SIGKILL: no cleanup, no goodbye
        first.wait(10)
    finally:
        if first.poll() is None:
            first.kill()
    job = get_job(session_factory, job_id)
    assert (job.status, job.attempts) == ("running", 1)

    second = start_worker(env, logs[1])
    try:
        wait_until(
            lambda: get_job(session_factory, job_id).status == "succeeded",
            timeout=60,
            what="the second worker to finish the job",
        )
        second.send_signal(signal.SIGTERM)
        assert second.wait(15) == 0  # clean shutdown
    finally:
        if second.poll() is None:
            second.kill()
    job = get_job(session_factory, job_id)
    assert job.attempts == 2 and job.locked_by is not None
    assert job.locked_by.endswith(f":{second.pid}")
    texts = [log.read_text() for log in logs]
    done = f"job {job_id} render clip_id={clip_id}: succeeded"
    assert [text.count(done) for text in texts] == [0, 1], texts
    clip = get_clip(session_factory, clip_id)
    assert clip.render_status == "ready"
    info = probe(settings.media_dir / clip.video_path)
    assert abs(int(info["frames"]) - round(clip.duration_s * 30)) <= 1
    # The killed render's temporaries are gone; only the finished files remain.
    assert media_files(settings) == [clip.poster_path, clip.video_path]


def test_worker_stops_when_parent_dies(settings, database_url, tmp_path):
    # As under `motionscribe serve`: serve can die without signalling its worker.
    log = tmp_path / "worker.log"
    env = {
        **os.environ,
        "MOTIONSCRIBE_DATA_DIR": str(settings.data_dir),
        "DATABASE_URL": database_url,
    }
    parent = subprocess.Popen(
        ["sh", "-c", f'"{sys.executable}" -m worker.main >"{log}" 2>&1 & echo $!; wait'],
        cwd=REPO_ROOT,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert parent.stdout is not None
    pid = int(parent.stdout.readline())

    def gone() -> bool:
        try:
            state = Path(f"/proc/{pid}/status").read_text()
        except FileNotFoundError:
            return True
        return "\nState:\tZ" in state  # exited, not yet reaped by its new parent

    try:
        wait_until(
            lambda: log.exists() and "started" in log.read_text(),
            timeout=30,
            what="the worker to start",
        )
        parent.kill()
        parent.wait(10)
        wait_until(gone, timeout=15, what="the orphaned worker to exit")
    finally:
        if parent.poll() is None:
            parent.kill()
        if not gone():
            os.kill(pid, signal.SIGKILL)
    text = log.read_text()
    assert "is gone: stopping" in text and "stopped" in text


def test_an_idle_worker_removes_describe_previews_over_an_hour_old(session_factory, settings):
    from app.clips import previews

    old = previews.store(settings.media_dir, owner_id=1, data=b"HIERARCHY\n")
    fresh = previews.store(settings.media_dir, owner_id=1, data=b"HIERARCHY\n")
    folder = settings.media_dir / previews.PREVIEW_DIR
    hour_ago = time.time() - previews.PREVIEW_TTL_S - 1
    for path in folder.glob(f"{old.token}.*"):
        os.utime(path, (hour_ago, hour_ago))
    worker = Worker(session_factory=session_factory, settings=settings, arguments={})
    worker.when_idle()
    assert sorted(p.stem for p in folder.iterdir()) == [fresh.token, fresh.token]
