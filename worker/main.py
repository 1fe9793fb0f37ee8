"""The worker process: claim jobs from the database and run them (``motionscribe worker``).

One loop per process: claim the oldest runnable job with a lease of ``job_lease_s``, run it in
a thread while this (main) thread renews the lease every third of it and watches for signals,
then record the outcome. A job that raises is retried after a growing delay until it has failed
``job_max_attempts`` times; then it stays ``failed`` with its error. The rules themselves
(leases, attempts, ownership) live in the job queue's backend, which the worker sees only as
:class:`app.jobs.queue.JobQueue`; an idle worker waits on it (polling every ``worker_poll_s``,
or woken at once by a backend that can, such as ``job_queue = notify``).

Shutdown: the first SIGTERM or SIGINT stops claiming and gives the running job
``SHUTDOWN_GRACE_S`` to finish; a job still running then (or at a second signal) is released
back to the queue without counting the attempt, and the process exits 0 at once. ``motionscribe
serve`` starts ``python -m worker.main`` and sends SIGTERM when it stops; since serve may die
without doing so (kill -9, or uvicorn re-raising the signal that stopped it), a worker started
that way also shuts down the same way when its parent process is gone.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from types import FrameType
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from app import metrics
from app.clips.models import Clip
from app.config import Settings, get_settings
from app.db import make_engine, make_session_factory
from app.jobs import queue as job_queue
from app.jobs.queue import ClaimedJob, JobQueue
from app.logs import (
    LOG_FORMAT_ENV,
    LOG_LEVEL_ENV,
    configure_logging,
    reset_request_id,
    set_request_id,
)
from app.training.models import ModelVersion
from worker import jobs

log = logging.getLogger(__name__)

JobFunction = Callable[..., None]
JOB_FUNCTIONS: dict[str, JobFunction] = {
    "render": jobs.render,
    "train": jobs.train,
    "stats": jobs.stats,
    "uncertainty": jobs.uncertainty,
    "preview": jobs.preview,
}
# What to clean up for a job whose worker died holding it: ``cleanup(session, job, failed=...,
# **arguments[kind])``.
RECLAIM_FUNCTIONS: dict[str, JobFunction] = {
    "render": jobs.reclaim_render,
    "train": jobs.reclaim_train,
}
SHUTDOWN_GRACE_S = 5.0
STATS_CHECK_S = 15.0  # how often an idle worker looks for a stale statistics snapshot
UNCERTAINTY_CHECK_S = 30.0  # how often an idle worker looks for clips the model has not scored
PREVIEW_SWEEP_S = 300.0  # how often an idle worker removes Describe previews over an hour old
UNCERTAINTY_RETRY_S = 600.0  # before queueing again for a clip a job left unscored
RETRY_BASE_S = 5.0  # first retry delay; doubles per attempt, at most RETRY_MAX_S
RETRY_MAX_S = 300.0
_TICK_S = 0.1  # how often the main thread looks at the running job and the stop flags


def job_arguments(settings: Settings) -> dict[str, dict[str, Any]]:
    """Keyword arguments of each job function, from the settings."""
    return {
        "render": {"media_dir": settings.media_dir},
        "preview": {"media_dir": settings.media_dir},
        "train": {"place": jobs.run_place(settings)},
        "uncertainty": {
            "models_dir": settings.models_dir,
            "media_dir": settings.media_dir,
            "min_authors": settings.min_authors,
        },
    }


def queue_uncertainty_of_new_clips(
    session: Session, last: tuple[int, int] | None = None
) -> tuple[int, int] | None:
    """Queue an ``uncertainty`` job when a model is active, a rendered clip has never been
    scored, and no such job is waiting. Returns (model version, first unscored clip) when it
    queued one, else None. ``last``: what the previous call queued; the same again means the
    job ran and that clip is still unscored (the model file is gone, say): nothing is queued,
    and the caller waits longer before asking again. (A newly active model queues its own job
    for every clip; this catches the clips that arrive after it.)"""
    active = session.scalar(select(ModelVersion.id).where(ModelVersion.is_active.is_(True)))
    if active is None:
        return None
    unscored = session.scalar(
        select(Clip.id)
        .where(
            Clip.render_status == "ready",
            Clip.uncertainty.is_(None),
            Clip.uncertainty_model.is_(None),
        )
        .order_by(Clip.id)
        .limit(1)
    )
    if unscored is None or last == (active, unscored):
        return None
    queued = job_queue.enqueue_unless_pending(
        session=session, kind="uncertainty", payload={"model_version": active}
    )
    session.commit()  # either way: the check held the producers' turn until now
    return None if queued is None else (active, unscored)


def default_worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


@dataclass
class _Outcome:
    status: str  # "succeeded", "failed" or "abandoned"
    error: str | None = None


class Worker:
    """The claim loop; :meth:`run` until :meth:`request_stop`, or :meth:`run_once` in tests.

    Parameters
    ----------
    session_factory : sessionmaker
    settings : Settings
        ``job_lease_s``, ``job_max_attempts``, ``worker_poll_s`` and the jobs' arguments.
    functions : mapping of str to callable, optional
        Job kind -> ``function(session, job, **arguments[kind])``; default :data:`JOB_FUNCTIONS`.
    arguments : mapping of str to dict, optional
        Default :func:`job_arguments` of the settings.
    worker_id : str, optional
        Default ``hostname:pid``.
    queue : JobQueue, optional
        Default the queue bound to ``session_factory`` (:func:`app.jobs.queue.bind`).
    retry_base_s : float
        Delay before the first retry of a failed job (doubling per attempt).
    """

    def __init__(
        self,
        *,
        session_factory: sessionmaker[Session],
        settings: Settings,
        functions: Mapping[str, JobFunction] | None = None,
        arguments: Mapping[str, dict[str, Any]] | None = None,
        worker_id: str | None = None,
        retry_base_s: float = RETRY_BASE_S,
        shutdown_grace_s: float = SHUTDOWN_GRACE_S,
        reclaim_from: Iterable[str] = (),
        queue: JobQueue | None = None,
    ) -> None:
        self.session_factory = session_factory
        self.queue = job_queue.bound(session_factory) if queue is None else queue
        self.settings = settings
        self.functions = dict(JOB_FUNCTIONS if functions is None else functions)
        self.arguments = dict(job_arguments(settings) if arguments is None else arguments)
        self.worker_id = worker_id or default_worker_id()
        self.retry_base_s = retry_base_s
        self.shutdown_grace_s = shutdown_grace_s
        self.reclaim_from = frozenset(reclaim_from)
        self.abandoned_thread: threading.Thread | None = None
        self.parent_pid: int | None = None  # stop when this process is no longer our parent
        self._stop = threading.Event()
        self._abandon = threading.Event()
        self._stop_time = 0.0
        self._next_uncertainty_check = 0.0
        self._next_stats_check = 0.0
        self._next_preview_sweep = 0.0
        self._last_uncertainty_queue: tuple[tuple[int, int], float] | None = None

    # --- control ----------------------------------------------------------------------------

    def request_stop(self, *, abandon: bool = False) -> None:
        """Stop claiming; with ``abandon``, also give up the running job now."""
        if not self._stop.is_set():
            self._stop_time = time.monotonic()
            self._stop.set()
        if abandon:
            self._abandon.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def _check_parent(self) -> None:
        if self.parent_pid is not None and not self._stop.is_set():
            if os.getppid() != self.parent_pid:
                log.info("parent process %d is gone: stopping", self.parent_pid)
                self.request_stop()

    def run(self) -> None:
        """Claim and run jobs until a stop is requested; an idle worker waits on the queue
        for at most ``worker_poll_s``."""
        log.info(
            "worker %s started: lease %.0f s, %d attempts, queue %s, poll %.1f s, kinds %s",
            self.worker_id,
            self.settings.job_lease_s,
            self.settings.job_max_attempts,
            self.queue.name,
            self.settings.worker_poll_s,
            ",".join(sorted(self.functions)),
        )
        self.reclaim()
        while not self._stop.is_set():
            self._check_parent()
            if self._stop.is_set():
                break
            try:
                worked = self.run_once()
            except SQLAlchemyError:
                log.exception("database error in the claim loop; retrying")
                worked = False
            if self.abandoned_thread is not None:
                break
            if not worked:
                self.when_idle()
                self.queue.wait(timeout_s=self.settings.worker_poll_s, stop=self._stop)
        log.info("worker %s stopped", self.worker_id)

    def reclaim(self) -> int:
        """Take back the jobs of the dead workers in ``reclaim_from``; how many there were."""
        if not self.reclaim_from:
            return 0
        with self.session_factory() as session:
            reclaimed = self.queue.reclaim(
                session=session,
                worker_ids=self.reclaim_from,
                max_attempts=self.settings.job_max_attempts,
            )
            for job, status in reclaimed:
                log.warning(
                    "job %d %s %s of dead worker %s: %s",
                    job.id,
                    job.kind,
                    _describe_payload(job.payload),
                    ", ".join(sorted(self.reclaim_from)),
                    "back in the queue" if status == "queued" else "failed (last attempt)",
                )
                cleanup = RECLAIM_FUNCTIONS.get(job.kind)
                if cleanup is None:
                    continue
                try:
                    cleanup(
                        session, job, failed=status == "failed", **self.arguments.get(job.kind, {})
                    )
                except Exception:  # noqa: BLE001 - cleaning up must not stop the worker
                    session.rollback()
                    log.exception("could not clean up after job %d", job.id)
        return len(reclaimed)

    def when_idle(self) -> None:
        """What the worker does between jobs: remove Describe previews over an hour old, queue
        a new statistics snapshot of a large dataset when the latest is stale, score new clips'
        uncertainty under the active model, and queue a timed training run when one is due
        (``auto_train_minutes``).
        A failure is logged; the claim loop goes on."""
        now = time.monotonic()
        if "preview" in self.functions and now >= self._next_preview_sweep:
            self._next_preview_sweep = now + PREVIEW_SWEEP_S
            from app.clips import previews

            try:
                previews.remove_expired(self.settings.media_dir)
            except OSError:
                log.exception("could not remove expired Describe previews")
        if "stats" in self.functions and now >= self._next_stats_check:
            self._next_stats_check = now + STATS_CHECK_S
            from app.stats import snapshots

            try:
                with self.session_factory() as session:
                    snapshots.queue_if_stale(session=session)
            except SQLAlchemyError:
                log.exception("could not check the statistics snapshot")
        if "uncertainty" in self.functions and now >= self._next_uncertainty_check:
            self._next_uncertainty_check = now + UNCERTAINTY_CHECK_S
            # What the last call queued is remembered for UNCERTAINTY_RETRY_S: a job that left
            # the same clip unscored is not queued again every 30 s.
            last = self._last_uncertainty_queue
            if last is not None and now - last[1] > UNCERTAINTY_RETRY_S:
                last = self._last_uncertainty_queue = None
            try:
                with self.session_factory() as session:
                    queued = queue_uncertainty_of_new_clips(session, last[0] if last else None)
                if queued is not None:
                    self._last_uncertainty_queue = (queued, now)
            except SQLAlchemyError:
                log.exception("could not check for clips without an uncertainty")
        if self.settings.auto_train_minutes <= 0 or "train" not in self.functions:
            return
        from app.training import triggers as run_triggers  # the train job imports runs, lazily

        try:
            with self.session_factory() as session:
                run = run_triggers.maybe_schedule_timed_run(
                    session=session, minutes=self.settings.auto_train_minutes
                )
            if run is not None:
                log.info(
                    "training run %d queued: %g minutes since the last run",
                    run.id,
                    self.settings.auto_train_minutes,
                )
        except SQLAlchemyError:
            log.exception("could not check for a timed training run")

    # --- one job ----------------------------------------------------------------------------

    def run_once(self) -> bool:
        """Claim one job and run it to its outcome; False if there was none to claim."""
        with self.session_factory() as session:
            job = self.queue.claim(
                session=session,
                worker_id=self.worker_id,
                lease_s=self.settings.job_lease_s,
                kinds=frozenset(self.functions),
                max_attempts=self.settings.job_max_attempts,
            )
            if job is None:
                return False
        token = set_request_id(job.request_id)
        try:
            return self._run_claimed(job)
        finally:
            reset_request_id(token)

    def _run_claimed(self, job: ClaimedJob) -> bool:
        attempt = job.attempts
        started = time.perf_counter()
        outcome = self._execute(job)
        seconds = time.perf_counter() - started
        with self.session_factory() as session:
            if outcome.status == "succeeded":
                recorded = self.queue.finish(session=session, job=job, worker_id=self.worker_id)
                status = "succeeded" if recorded else None
            elif outcome.status == "failed":
                retry_in_s = min(RETRY_MAX_S, self.retry_base_s * 2 ** (attempt - 1))
                status = self.queue.fail(
                    session=session,
                    job=job,
                    error=outcome.error or "unknown error",
                    worker_id=self.worker_id,
                    max_attempts=self.settings.job_max_attempts,
                    retry_in_s=retry_in_s,
                )
                if status is not None:
                    status = (
                        f"failed, retry in {retry_in_s:g} s" if status == "queued" else "failed"
                    )
            else:
                recorded = self.queue.release(session=session, job=job, worker_id=self.worker_id)
                status = "released" if recorded else None
        metrics.instruments().jobs.labels(
            kind=job.kind, outcome=_outcome_label(outcome.status, status)
        ).inc()
        metrics.instruments().job_seconds.labels(kind=job.kind).observe(seconds)
        last_line = (outcome.error or "").strip().splitlines()[-1:] or [""]
        log.info(
            "job %d %s %s: %s in %.2f s (attempt %d of %d)%s",
            job.id,
            job.kind,
            _describe_payload(job.payload),
            outcome.status if status is None else status,
            seconds,
            attempt,
            self.settings.job_max_attempts,
            f": {last_line[0]}" if outcome.error else "",
        )
        if status is None:
            log.warning("job %d was taken over by another worker; outcome not recorded", job.id)
        return True

    def _execute(self, job: ClaimedJob) -> _Outcome:
        """Run the job's function in a thread; renew its lease here meanwhile."""
        function = self.functions.get(job.kind)
        if function is None:
            return _Outcome("failed", f"no function for job kind {job.kind!r}")
        kwargs = self.arguments.get(job.kind, {})
        result: list[_Outcome] = []
        done = threading.Event()

        def target() -> None:
            set_request_id(job.request_id)  # a new thread starts with an empty context
            try:
                with self.session_factory() as session:
                    function(session, job, **kwargs)
                result.append(_Outcome("succeeded"))
            except BaseException:  # the job's failure is data for the queue, not a crash here
                result.append(_Outcome("failed", traceback.format_exc(limit=20)))
            finally:
                done.set()

        thread = threading.Thread(target=target, name=f"job-{job.id}", daemon=True)
        thread.start()
        renew_every = max(self.settings.job_lease_s / 3.0, _TICK_S)
        next_renewal = time.monotonic() + renew_every
        while not done.wait(_TICK_S):
            self._check_parent()
            now = time.monotonic()
            if self._abandon.is_set() or (
                self._stop.is_set() and now - self._stop_time > self.shutdown_grace_s
            ):
                log.warning("shutting down: giving job %d back to the queue", job.id)
                self.abandoned_thread = thread
                return _Outcome("abandoned")
            if now >= next_renewal:
                next_renewal = now + renew_every
                self._renew(job)
        thread.join()
        return result[0]

    def _renew(self, job: ClaimedJob) -> None:
        try:
            with self.session_factory() as session:
                held = self.queue.renew_lease(
                    session=session,
                    job=job,
                    worker_id=self.worker_id,
                    lease_s=self.settings.job_lease_s,
                )
        except SQLAlchemyError:
            log.exception("could not renew the lease of job %d; trying again", job.id)
            return
        if not held:
            log.warning("lost the lease of job %d (another worker may be running it)", job.id)


def _outcome_label(outcome: str, recorded: str | None) -> str:
    """succeeded, retried, failed, released, or lost (another worker had taken the job over)."""
    if recorded is None:
        return "lost"
    if outcome == "failed":
        return "retried" if recorded.startswith("failed, retry") else "failed"
    return outcome if outcome != "abandoned" else "released"


def _describe_payload(payload: Mapping[str, Any]) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(payload.items())) or "-"


def main(*, watch_parent: bool = False, reclaim_from: Iterable[str] = ()) -> int:
    """Run a worker with the settings from the environment until SIGTERM/SIGINT; exit 0.

    ``watch_parent``: also stop when the parent process exits (``python -m worker.main``, as
    ``motionscribe serve`` starts it; ``motionscribe worker`` runs without). ``reclaim_from``:
    ids of dead workers whose jobs to take back first.
    """
    if not logging.getLogger().handlers:
        # Started by serve (python -m worker.main): log as serve was told to.
        level = os.environ.get(LOG_LEVEL_ENV, "INFO").upper()
        configure_logging(
            logging.getLevelNamesMapping().get(level, logging.INFO),
            os.environ.get(LOG_FORMAT_ENV, "text"),
        )
    settings = get_settings()
    if metrics.multiprocess_dir() is None:
        metrics.use_multiprocess_dir(settings.data_dir / "metrics")
    import app.models  # noqa: F401  (the ORM needs every table the jobs' rows refer to)

    url = settings.resolved_database_url
    engine = make_engine(url)
    queue = job_queue.get_queue(settings.job_queue, url)
    worker = Worker(
        session_factory=job_queue.bind(make_session_factory(engine), queue),
        settings=settings,
        reclaim_from=reclaim_from,
    )
    if watch_parent:
        worker.parent_pid = os.getppid()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        again = worker.stopping
        log.info("%s: %s", signal.Signals(signum).name, "abandoning" if again else "stopping")
        worker.request_stop(abandon=again)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        worker.run()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if worker.abandoned_thread is not None and worker.abandoned_thread.is_alive():
        # The job's thread cannot be stopped from outside; its work is void now that the job
        # is back in the queue, so leave at once rather than wait for it.
        logging.shutdown()
        os._exit(0)
    queue.close()
    engine.dispose()
    return 0


def _parse_args(argv: list[str]) -> list[str]:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m worker.main")
    parser.add_argument(
        "--reclaim", action="append", default=[], metavar="WORKER_ID", help="a dead worker's id"
    )
    return list(parser.parse_args(argv).reclaim)


if __name__ == "__main__":
    raise SystemExit(main(watch_parent=True, reclaim_from=_parse_args(sys.argv[1:])))
