"""Clips: validated upload (the learner's BVH reader decides), dedupe by SHA-256, media paths."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.bounds import check_name
from app.clips.models import Clip
from app.clips.motion_input import motion_input
from app.db import get_or_404
from app.errors import InvalidInput, NotFound
from app.jobs import queue as job_queue
from app.motion.bvh import NO_LIMITS, BVHLimits, Motion, parse_bvh, write_bvh
from app.motion.positions import (
    HUMANML3D_BVH_JOINTS,
    HUMANML3D_FPS,
    NPY_SUFFIX,
    positions_to_motion,
    read_npy,
)
from app.motion.skeleton import map_key_joints

MEDIA_KINDS = frozenset({"video", "poster", "bvh"})


def detect_rig(motion: Motion) -> str:
    names = motion.joint_names
    if any(n.startswith("CC_Base_") for n in names):
        return "iclone"
    if {"UpperArm_L", "LowerLeg_R", "Hips"} <= set(names):
        return "bandai"
    if tuple(n for n in names if not n.endswith("_End")) == HUMANML3D_BVH_JOINTS:
        return "humanml3d"  # joint positions (app.motion.positions)
    return "other"


def is_positions_file(filename: str) -> bool:
    """A HumanML3D joint-position array (``.npy``) rather than a BVH."""
    return filename.lower().endswith(NPY_SUFFIX)


def _positions_motion(filename: str, data: bytes, limits: BVHLimits) -> Motion:
    """The motion of a joint-position array, held to the BVH limits (frames, duration)."""
    max_frames = limits.max_frames
    if limits.max_duration_s is not None:
        by_duration = int(limits.max_duration_s * HUMANML3D_FPS)
        max_frames = by_duration if max_frames is None else min(max_frames, by_duration)
    with motion_input(filename):
        return positions_to_motion(read_npy(data, max_frames=max_frames))


def stored_bytes(filename: str, data: bytes, limits: BVHLimits = NO_LIMITS) -> bytes:
    """What the clip store keeps of an upload: a BVH as it came, an array as the BVH of its
    position channels (``app.motion.positions``), so every reader downstream reads a BVH."""
    if not is_positions_file(filename):
        return data
    return write_bvh(_positions_motion(filename, data, limits), precision=9).encode()


def parse_upload(filename: str, data: bytes, limits: BVHLimits = NO_LIMITS) -> Motion:
    """The parsed motion (a BVH, or a HumanML3D ``.npy`` joint array), or InvalidInput carrying
    the reader's message (with its line)."""
    if not data:
        raise InvalidInput(f"{filename}: empty file")
    if is_positions_file(filename):
        motion = _positions_motion(filename, data, limits)
    else:
        with motion_input(filename):
            motion = parse_bvh(data, limits)
    if motion.n_frames < 2:
        raise InvalidInput(
            f"{filename}: the motion has {motion.n_frames} frame(s); need at least 2"
        )
    with motion_input(filename):
        map_key_joints(motion.joint_names)
    return motion


def _write_atomically(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".upload-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def stage_clip(
    *,
    session: Session,
    media_dir: Path,
    filename: str,
    data: bytes,
    uploaded_by: int | None,
    limits: BVHLimits = NO_LIMITS,
    stored: bytes | None = None,
) -> tuple[Clip, Path | None]:
    """Add a validated BVH as a clip (row, render job, file) to the session's transaction,
    without committing: (clip, the file written). A file already stored (same SHA-256, in the
    database or earlier in this transaction) gives that clip and None.

    The caller commits, or rolls back and removes the file written; the row is flushed before
    the file is written, so a racing upload of the same bytes waits on the unique SHA-256.
    ``stored``: what the store keeps of ``data`` (``stored_bytes``), when the caller has it.
    """
    name = Path(filename).name[:255] or "clip.bvh"
    try:
        check_name(name)
    except ValueError as e:
        raise InvalidInput(f"the file name {name!r} {e}") from None
    if stored is None:
        stored = stored_bytes(name, data, limits)  # an array: the BVH of its positions
    data = stored
    digest = hashlib.sha256(data).hexdigest()
    existing = session.scalar(select(Clip).where(Clip.sha256 == digest))
    if existing is not None:
        return existing, None
    motion = parse_upload(name if not is_positions_file(name) else f"{name}.bvh", data, limits)
    relative = f"clips/{digest}.bvh"
    clip = Clip(
        name=name,
        sha256=digest,
        rig=detect_rig(motion),
        n_joints=len(motion.joints),
        fps=motion.fps,
        n_frames=motion.n_frames,
        duration_s=motion.duration_s,
        bvh_path=relative,
        uploaded_by=uploaded_by,
    )
    session.add(clip)
    session.flush()
    job_queue.enqueue(session=session, kind="render", payload={"clip_id": clip.id})
    path = media_dir / relative
    _write_atomically(path, data)
    return clip, path


def create_from_upload(
    *,
    session: Session,
    media_dir: Path,
    filename: str,
    data: bytes,
    uploaded_by: int | None,
    limits: BVHLimits = NO_LIMITS,
) -> tuple[Clip, bool]:
    """(clip, created). A file already uploaded (same SHA-256) returns the existing clip.

    The BVH is validated first; the file and the row (with its render job) are written so that
    a failure leaves neither behind (``stage_clip``, then one commit). The unique SHA-256 makes
    a racing upload of the same bytes wait (PostgreSQL: on the index entry; SQLite: on the write
    lock) and then fail, so only the winner writes the file, and a loser never deletes the
    winner's file.
    """
    written: Path | None = None
    stored = stored_bytes(Path(filename).name, data, limits)
    try:
        clip, written = stage_clip(
            session=session,
            media_dir=media_dir,
            filename=filename,
            data=data,
            uploaded_by=uploaded_by,
            limits=limits,
            stored=stored,
        )
        if written is None:
            return clip, False
        session.commit()
    except BaseException:
        session.rollback()
        # Two uploads of the same file racing: the loser returns the winner's clip (whose file
        # has these very bytes, so it stays even if this request wrote it).
        digest = hashlib.sha256(stored).hexdigest()
        existing = session.scalar(select(Clip).where(Clip.sha256 == digest))
        if existing is not None:
            return existing, False
        if written is not None:
            written.unlink(missing_ok=True)
        raise
    return clip, True


def get(*, session: Session, clip_id: int) -> Clip:
    return get_or_404(session, Clip, clip_id, "clip")


def list_all(*, session: Session, offset: int = 0, limit: int = 100) -> list[Clip]:
    return list(session.scalars(select(Clip).order_by(Clip.id).offset(offset).limit(limit)))


def media_file(*, media_dir: Path, clip: Clip, kind: str) -> Path:
    """The clip's ``bvh``, rendered ``video`` or ``poster`` on disk, or NotFound saying why not."""
    if kind not in MEDIA_KINDS:
        raise InvalidInput(f"media kind must be one of {', '.join(sorted(MEDIA_KINDS))}")
    relative = {"video": clip.video_path, "poster": clip.poster_path, "bvh": clip.bvh_path}[kind]
    if not relative:
        state = {
            "pending": "it is waiting to be rendered",
            "rendering": "it is being rendered",
            "failed": f"its render failed: {clip.render_error or 'no error recorded'}",
        }.get(clip.render_status, f"render status {clip.render_status}")
        raise NotFound(f"clip {clip.id} has no {kind} yet: {state}")
    root = media_dir.resolve()
    path = (root / relative).resolve()
    if not path.is_relative_to(root) or not path.is_file():
        raise NotFound(f"clip {clip.id}: the {kind} file is missing from the media directory")
    return path


def delete(*, session: Session, media_dir: Path, clip_id: int) -> None:
    """Delete the row (cascading to annotations and segments), then its files."""
    clip = get(session=session, clip_id=clip_id)
    paths = [p for p in (clip.bvh_path, clip.video_path, clip.poster_path) if p]
    session.delete(clip)
    session.commit()
    for relative in paths:
        (media_dir / relative).unlink(missing_ok=True)
