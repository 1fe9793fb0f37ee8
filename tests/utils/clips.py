"""Clips stored through the upload service, and the worker's render run in-process."""

from __future__ import annotations

import shutil

import numpy as np
from sqlalchemy import select

from app.clips import service as clip_service
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.jobs.models import Job


def add_clip(
    session_factory,
    settings,
    action: str = "walk",
    *,
    seed: int = 0,
    fps: float = 30.0,
    duration_s: float | None = None,
    render_status: str = "ready",
) -> Clip:
    """A synthetic clip stored through the upload service."""
    data = make_clip(action, rng=np.random.default_rng(seed), fps=fps, duration_s=duration_s)
    with session_factory() as session:
        clip, created = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename=f"{action}-{seed}.bvh",
            data=data.encode(),
            uploaded_by=None,
        )
        assert created
        clip.render_status = render_status
        session.commit()
        return clip


# The annotate page's clips: long enough to step through, at the rate the page steps by.
CLIP_S = 4.0
FPS = 30


def add_clips(session_factory, settings, actions, *, media=None) -> list[int]:
    """Upload synthetic clips; with ``media``, give each a rendered video and poster."""
    ids = []
    rng = np.random.default_rng(7)
    with session_factory() as session:
        for action in actions:
            data = make_clip(action, rng=rng, fps=FPS, duration_s=CLIP_S).encode()
            clip, _ = clip_service.create_from_upload(
                session=session,
                media_dir=settings.media_dir,
                filename=f"{action}.bvh",
                data=data,
                uploaded_by=None,
            )
            if media is not None:
                (settings.media_dir / "renders").mkdir(parents=True, exist_ok=True)
                video, poster = f"renders/{clip.id}.mp4", f"renders/{clip.id}.png"
                shutil.copy(media / "clip.mp4", settings.media_dir / video)
                shutil.copy(media / "poster.png", settings.media_dir / poster)
                clip.video_path, clip.poster_path, clip.render_status = video, poster, "ready"
                session.commit()
            ids.append(clip.id)
    return ids


def render_clip(session_factory, media_dir, clip_id: int) -> bool:
    """Run the worker's render job of the clip directly; False if the worker has no render."""
    try:
        from worker.jobs import render
    except ImportError:
        return False
    with session_factory() as session:
        for job in session.scalars(select(Job).where(Job.kind == "render")):
            if job.payload.get("clip_id") == clip_id:
                render(session, job, media_dir=media_dir)
                return True
    return False
