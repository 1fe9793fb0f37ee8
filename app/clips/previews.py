"""Preview videos of clips uploaded to Describe: kept for an hour, then gone.

Describe reads an upload and forgets it. When the user asks for a preview, the BVH is kept under
``previews/<token>.bvh`` with its owner (``<token>.json``) and the worker renders
``previews/<token>.mp4``, so the Describe page can play the timeline's pieces as it does for a
library clip. The token is a random secret and only its owner may read it. Everything of a
preview older than ``PREVIEW_TTL_S`` is removed (``remove_expired``: when a preview is stored
and when the worker renders one). Previews are not clips: no row, no search, no training.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import time
from dataclasses import dataclass
from pathlib import Path

from app.clips import media
from app.errors import NotFound
from app.motion.bvh import read_bvh
from app.motion.render import MotionRenderer

PREVIEW_DIR = "previews"
PREVIEW_TTL_S = 3600.0
TOKEN_PATTERN = r"^[A-Za-z0-9_-]{32,64}$"  # secrets.token_urlsafe(32): 43 characters
_TOKEN = re.compile(TOKEN_PATTERN)


@dataclass(frozen=True)
class PreviewStatus:
    token: str
    status: str  # "rendering", "ready" or "failed"
    expires_at: float  # Unix time
    error: str | None = None


def _paths(media_dir: Path, token: str) -> tuple[Path, Path, Path, Path]:
    """(BVH, owner, video, failure note) of a preview; NotFound for a malformed token."""
    if not _TOKEN.fullmatch(token):
        raise NotFound("no such preview")
    folder = media_dir / PREVIEW_DIR
    return (
        folder / f"{token}.bvh",
        folder / f"{token}.json",
        folder / f"{token}.mp4",
        folder / f"{token}.failed",
    )


def remove_expired(
    media_dir: Path, *, now: float | None = None, ttl_s: float = PREVIEW_TTL_S
) -> int:
    """Delete every preview file older than ``ttl_s``; returns how many files went."""
    folder = media_dir / PREVIEW_DIR
    if not folder.is_dir():
        return 0
    now = time.time() if now is None else now
    removed = 0
    for path in folder.iterdir():
        try:
            if now - path.stat().st_mtime > ttl_s:
                path.unlink()
                removed += 1
        except FileNotFoundError:
            continue  # another process removed it first
    return removed


def store(media_dir: Path, *, owner_id: int, data: bytes) -> PreviewStatus:
    """Keep an uploaded BVH for its preview; the worker renders it (``render``)."""
    remove_expired(media_dir)
    token = secrets.token_urlsafe(32)
    bvh, owner, _, _ = _paths(media_dir, token)
    bvh.parent.mkdir(parents=True, exist_ok=True)
    partial = bvh.with_suffix(".partial")
    partial.write_bytes(data)
    owner.write_text(json.dumps({"owner_id": owner_id}), encoding="utf-8")
    os.replace(partial, bvh)
    return PreviewStatus(token, "rendering", time.time() + PREVIEW_TTL_S)


def status(media_dir: Path, *, token: str, user_id: int) -> PreviewStatus:
    """The preview's state; NotFound when it expired, never was, or is someone else's."""
    bvh, owner, video, failed = _paths(media_dir, token)
    try:
        record = json.loads(owner.read_text(encoding="utf-8"))
        created = owner.stat().st_mtime
    except (FileNotFoundError, ValueError):
        raise NotFound("no such preview (previews are kept for an hour)") from None
    if record.get("owner_id") != user_id or time.time() - created > PREVIEW_TTL_S:
        raise NotFound("no such preview (previews are kept for an hour)")
    expires = created + PREVIEW_TTL_S
    if video.is_file():
        return PreviewStatus(token, "ready", expires)
    if failed.is_file():
        return PreviewStatus(token, "failed", expires, failed.read_text(encoding="utf-8"))
    if not bvh.is_file():
        raise NotFound("no such preview (previews are kept for an hour)")
    return PreviewStatus(token, "rendering", expires)


def video_file(media_dir: Path, *, token: str, user_id: int) -> Path:
    """The rendered MP4 of the user's preview; NotFound until it is ready."""
    if status(media_dir, token=token, user_id=user_id).status != "ready":
        raise NotFound("the preview video is not ready yet")
    return _paths(media_dir, token)[2]


def render(media_dir: Path, *, token: str) -> None:
    """Render a stored preview's video (the worker's ``preview`` job); a preview that expired
    meanwhile is nothing to do. A failure is written beside it for the page to show."""
    remove_expired(media_dir)
    bvh, _, video, failed = _paths(media_dir, token)
    if not bvh.is_file():
        return
    partial = video.with_suffix(".rendering.mp4")
    try:
        media.encode_motion(MotionRenderer(read_bvh(bvh)), partial)
        os.replace(partial, video)
    except Exception as e:
        partial.unlink(missing_ok=True)
        failed.write_text(f"{type(e).__name__}: {e}"[:500], encoding="utf-8")
        raise
