"""The worker's jobs: plain functions of a session and a claimed job (``worker/main.py`` claims
and schedules them; ``job.payload`` is what the producer queued). Each commits its own changes
and raises on failure, so the claim loop can record the error and retry."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import CursorResult, update
from sqlalchemy.orm import Session

from app import metrics
from app.clips import media
from app.clips.models import Clip
from app.clips.motion_input import motion_input
from app.jobs.queue import ClaimedJob
from app.motion.bvh import read_bvh
from app.training.run_place import RunPlace

if TYPE_CHECKING:
    from app.config import Settings

log = logging.getLogger(__name__)


def render(session: Session, job: ClaimedJob, *, media_dir: Path) -> None:
    """Render the clip ``job.payload["clip_id"]`` to its MP4 and poster.

    The clip goes ``rendering`` -> ``ready`` (with ``video_path`` and ``poster_path``), or
    ``failed`` with ``render_error`` (and the exception re-raised). A clip deleted before or
    during the render is not an error: there is nothing left to render, and files written for
    it meanwhile are removed.
    """
    clip_id = int(job.payload["clip_id"])
    clip = session.get(Clip, clip_id)
    if clip is None:
        log.info("clip %d no longer exists; nothing to render", clip_id)
        return
    clip.render_status, clip.render_error = "rendering", None
    bvh_path = media_dir / clip.bvh_path
    session.commit()
    try:
        with motion_input(clip.name):  # a stored file the reader refuses: said as such
            motion = read_bvh(bvh_path)
        result = media.write_clip_media(motion=motion, media_dir=media_dir, clip_id=clip_id)
    except Exception as e:
        session.rollback()
        session.execute(
            update(Clip)
            .where(Clip.id == clip_id)
            .values(render_status="failed", render_error=f"{type(e).__name__}: {e}"[:2000])
        )
        session.commit()
        raise
    updated: CursorResult[Any] = session.execute(  # type: ignore[assignment]
        update(Clip)
        .where(Clip.id == clip_id)
        .values(
            video_path=result.video_path,
            poster_path=result.poster_path,
            render_status="ready",
            render_error=None,
        )
    )
    session.commit()
    if updated.rowcount == 0:  # deleted while rendering: its files would be orphans
        media.remove_clip_media(media_dir, clip_id)
        log.info("clip %d was deleted while rendering; its media were removed", clip_id)
        return
    log.info(
        "clip %d rendered: %d frames at %g fps in %.2f s",
        clip_id,
        result.n_frames,
        result.fps,
        result.seconds,
    )


def preview(session: Session, job: ClaimedJob, *, media_dir: Path) -> None:
    """Render the Describe upload ``job.payload["token"]``'s preview video (kept an hour)."""
    from app.clips import previews

    previews.render(media_dir, token=str(job.payload["token"]))
    log.info("preview %s rendered", str(job.payload["token"])[:8])


def uncertainty(
    session: Session, job: ClaimedJob, *, models_dir: Path, media_dir: Path, min_authors: int = 1
) -> None:
    """Score clips' uncertainty with model version ``job.payload["model_version"]`` (all its
    unscored rendered clips, or ``job.payload["clip_ids"]``), for the ``uncertain`` task
    strategy, and store its drafts of them (sentences ``min_authors`` annotators wrote)."""
    from app.training.uncertainty import refresh_uncertainties  # loads the learner

    clip_ids = job.payload.get("clip_ids")
    n_done = refresh_uncertainties(
        session=session,
        models_dir=models_dir,
        media_dir=media_dir,
        version_id=int(job.payload["model_version"]),
        clip_ids=None if clip_ids is None else [int(i) for i in clip_ids],
        min_authors=min_authors,
        on_progress=lambda n: log.info("uncertainty of %d clips scored", n),
    )
    log.info("uncertainty job done: %d clips scored", n_done)


def stats(session: Session, job: ClaimedJob) -> None:
    """Compute the dataset statistics and store them as the latest snapshot (large datasets)."""
    from app.stats import snapshots

    snapshots.compute_snapshot(session=session)


def run_place(settings: Settings) -> RunPlace:
    """Where and with what training runs execute, from the settings."""
    return RunPlace(
        models_dir=settings.models_dir,
        media_dir=settings.media_dir,
        overrides=dict(settings.train_overrides),
        n_jobs=settings.train_jobs,
        scheduler_address=settings.dask_scheduler,
        drafts=settings.train_drafts,
    )


def train(session: Session, job: ClaimedJob, *, place: RunPlace) -> None:
    """Run the training run ``job.payload["run_id"]`` (the training service does the work)."""
    from app.training.runs import execute_run  # imports the learner only when training

    started = time.perf_counter()
    execute_run(session=session, run_id=int(job.payload["run_id"]), place=place)
    metrics.instruments().training_seconds.observe(time.perf_counter() - started)


# --- after a worker died holding a job ----------------------------------------------------------


def reclaim_render(session: Session, job: ClaimedJob, *, failed: bool, media_dir: Path) -> None:
    """The render's temporaries go; the clip waits again (or shows the failure)."""
    clip_id = int(job.payload["clip_id"])
    media.remove_stale_temporaries(media_dir, clip_id)
    values = (
        {"render_status": "failed", "render_error": "the worker died while rendering"}
        if failed
        else {"render_status": "pending"}
    )
    session.execute(
        update(Clip).where(Clip.id == clip_id, Clip.render_status == "rendering").values(**values)
    )
    session.commit()


def reclaim_train(session: Session, job: ClaimedJob, *, failed: bool, place: RunPlace) -> None:
    """The run's partial model files go; the run waits again (or shows the failure)."""
    from app.training.runs import interrupted

    interrupted(
        session=session,
        run_id=int(job.payload["run_id"]),
        models_dir=place.models_dir,
        failed=failed,
    )
