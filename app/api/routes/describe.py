"""Describe an uploaded BVH clip in sentences with the active model (stores nothing, unless
the user asks for a preview video: ``app.clips.previews``, kept an hour, owner only)."""

from __future__ import annotations

import functools
import math
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Path, Request
from fastapi.responses import FileResponse

from app import metrics, ratelimit
from app.api.uploads import multipart_body, read_file_upload
from app.auth import CurrentUser
from app.bounds import MAX_SECONDS, TEXT_PATTERN, check_text
from app.clips import previews
from app.clips import service as clip_service
from app.deps import SessionDep, SettingsDep, app_root
from app.errors import InvalidInput
from app.jobs import queue as job_queue
from app.routing import MULTIPART_OVERHEAD_BYTES, UPLOAD, GuardedRoute, body_limit
from app.training import serving
from app.training.schemas import DescriptionPublic, PreviewPublic
from app.users.models import User

router = APIRouter(route_class=GuardedRoute)

_DESCRIBE_BODY = multipart_body(
    "a BVH clip, or HumanML3D joint positions (.npy)",
    {
        "start_s": {
            "type": "number",
            "minimum": 0,
            "maximum": MAX_SECONDS,
            "description": "segment start",
        },
        "end_s": {
            "type": "number",
            "minimum": 0,
            "maximum": MAX_SECONDS,
            "description": "segment end, after start_s",
        },
        "k": {
            "type": "integer",
            "minimum": 1,
            "maximum": serving.MAX_K,
            "default": 5,
            "description": "how many sentences",
        },
        "subject": {
            "type": "string",
            "maxLength": 64,
            "pattern": TEXT_PATTERN,
            "description": "the sentences' subject, e.g. 'she' (default: the crowd's)",
        },
        "timeline": {
            "type": "boolean",
            "default": False,
            "description": "also split the clip into motion primitives, each described",
        },
        "preview": {
            "type": "boolean",
            "default": False,
            "description": "keep the upload an hour for a preview video the worker "
            "renders (otherwise nothing of it is stored)",
        },
    },
    required=("file",),
)


@dataclass(frozen=True)
class DescribeRequest:
    filename: str
    data: bytes
    start_s: float | None
    end_s: float | None
    k: int
    subject: str | None
    timeline: bool
    preview: bool = False


def _number(value: Any, name: str) -> float | None:
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be a number of seconds (got {value!r})") from None
    if not math.isfinite(number) or not 0 <= number <= MAX_SECONDS:
        raise InvalidInput(f"{name} must be a time from 0 to {MAX_SECONDS:g} s (got {value!r})")
    return number


def _subject(value: Any) -> str | None:
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        return check_text(str(value).strip())
    except ValueError as e:
        raise InvalidInput(f"subject: {e}") from None


def _flag(value: Any, name: str) -> bool:
    if value is None or (isinstance(value, str) and not value.strip()):
        return False
    text = str(value).strip().lower()
    if text in {"true", "1", "on", "yes"}:
        return True
    if text in {"false", "0", "off", "no"}:
        return False
    raise InvalidInput(f"{name} must be true or false (got {value!r})")


def _count(value: Any) -> int:
    if value is None or (isinstance(value, str) and not value.strip()):
        return 5
    try:
        return int(str(value)[:20])
    except (TypeError, ValueError):
        raise InvalidInput(f"k must be a whole number (got {str(value)[:40]!r})") from None


def describe_allowed(request: Request, user: CurrentUser, settings: SettingsDep) -> User:
    """The user, after counting this call against their describe rate limit (429)."""
    ratelimit.limit_describe(
        request.app.state.rate_limiter, user_id=user.id, per_minute=settings.describe_per_minute
    )
    return user


async def describe_slot(
    request: Request, settings: SettingsDep, user: Annotated[User, Depends(describe_allowed)]
) -> AsyncIterator[User]:
    """The user, holding this process's describe budget (one request a user, a few at once,
    their upload's bytes) from before the body is read until the describe is done."""
    declared = request.headers.get("content-length", "")
    n_bytes = (
        int(declared)
        if declared.isdigit()
        else settings.upload_max_bytes + MULTIPART_OVERHEAD_BYTES  # the most it may send
    )
    with request.app.state.describe_budget.hold(user_id=user.id, n_bytes=n_bytes):
        yield user


async def read_describe_request(
    request: Request, settings: SettingsDep, _user: Annotated[User, Depends(describe_slot)]
) -> DescribeRequest:
    """The multipart ``file`` and fields, the file held to the upload limit as it arrives."""
    upload = await read_file_upload(
        request,
        max_bytes=settings.upload_max_bytes,
        default_name="upload.bvh",
        fields=frozenset({"start_s", "end_s", "k", "subject", "timeline", "preview"}),
    )
    return DescribeRequest(
        filename=upload.filename,
        data=upload.data,
        start_s=_number(upload.fields.get("start_s"), "start_s"),
        end_s=_number(upload.fields.get("end_s"), "end_s"),
        k=_count(upload.fields.get("k")),
        subject=_subject(upload.fields.get("subject")),
        timeline=_flag(upload.fields.get("timeline"), "timeline"),
        preview=_flag(upload.fields.get("preview"), "preview"),
    )


async def _watch_for_disconnect(request: Request, deadline: serving.Deadline) -> None:
    """Cancel the describe when its client goes away (the body is read by now, so the next
    message is the disconnect)."""
    while (await request.receive())["type"] != "http.disconnect":
        pass
    deadline.cancelled.set()


async def _run_watching(
    request: Request, deadline: serving.Deadline, work: Callable[[], DescriptionPublic]
) -> DescriptionPublic:
    """``work`` in a thread while the client is watched; its error raised as it is (a task
    group would wrap it in an ExceptionGroup, which no error handler knows)."""
    outcome: list[DescriptionPublic] = []
    failure: list[BaseException] = []

    async def run() -> None:
        try:
            outcome.append(await anyio.to_thread.run_sync(work))
        except Exception as e:  # noqa: BLE001 - raised again below, outside the task group
            failure.append(e)

    async with anyio.create_task_group() as watching:
        watching.start_soon(_watch_for_disconnect, request, deadline)
        await run()
        watching.cancel_scope.cancel()
    if failure:
        raise failure[0]
    return outcome[0]


@router.post("/describe", openapi_extra={"requestBody": _DESCRIBE_BODY})
@body_limit(UPLOAD)
async def describe(
    body: Annotated[DescribeRequest, Depends(read_describe_request)],
    user: Annotated[User, Depends(describe_slot)],  # the same call as the body's: counted once
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
) -> DescriptionPublic:
    """Top-k sentences and the recognised motion symbols of a clip, or of [start_s, end_s];
    with ``timeline=true`` also its motion primitives, each described.

    Annotators get only meanings at least MOTIONSCRIBE_MIN_AUTHORS different annotators wrote
    (so possibly fewer than k); researchers and admins get all. One describe a user and a few
    at once per process (429 with Retry-After); the uploads being read share a byte budget
    (503); a describe stops after MOTIONSCRIBE_DESCRIBE_TIMEOUT_S (503) or when its client
    goes away.
    """
    deadline = serving.Deadline(timeout_s=settings.describe_timeout_s)
    work = functools.partial(
        serving.describe_upload,
        session=session,
        models_dir=settings.models_dir,
        filename=body.filename,
        data=body.data,
        start_s=body.start_s,
        end_s=body.end_s,
        k=body.k,
        limits=settings.bvh_limits,
        subject=body.subject,
        timeline=body.timeline,
        min_authors=None if user.has_role("researcher") else settings.min_authors,
        deadline=deadline,
    )
    with metrics.instruments().describe_seconds.time():
        result = await _run_watching(request, deadline, work)

    preview = None
    if body.preview:
        # Described: the upload is a valid motion. Kept for its video only when asked for, as a
        # BVH (a joint-position array as the BVH of its positions).
        motion_bvh = clip_service.stored_bytes(body.filename, body.data, settings.bvh_limits)
        stored = await anyio.to_thread.run_sync(
            functools.partial(previews.store, settings.media_dir, owner_id=user.id, data=motion_bvh)
        )

        def queue() -> None:
            job_queue.enqueue(session=session, kind="preview", payload={"token": stored.token})
            session.commit()

        await anyio.to_thread.run_sync(queue)
        preview = _preview_public(request, stored)

    return result.model_copy(update={"preview": preview})


def _preview_public(request: Request, state: previews.PreviewStatus) -> PreviewPublic:
    base = f"{app_root(request)}/api/v1/describe/previews/{state.token}"
    return PreviewPublic(
        token=state.token,
        status=state.status,
        expires_at=datetime.fromtimestamp(state.expires_at, tz=UTC),
        status_url=base,
        video_url=f"{base}/video" if state.status == "ready" else None,
        error=state.error,
    )


@router.get("/describe/previews/{token}", response_model=PreviewPublic)
def read_preview(
    token: Annotated[str, Path(max_length=64, pattern=previews.TOKEN_PATTERN)],
    request: Request,
    user: CurrentUser,
    settings: SettingsDep,
) -> PreviewPublic:
    """The preview of one's own Describe upload: rendering, ready (with its video) or failed;
    404 once it expired (an hour) or for anyone else's."""
    return _preview_public(
        request, previews.status(settings.media_dir, token=token, user_id=user.id)
    )


@router.get(
    "/describe/previews/{token}/video",
    response_class=FileResponse,
    responses={200: {"content": {"video/mp4": {}}}},
)
def read_preview_video(
    token: Annotated[str, Path(max_length=64, pattern=previews.TOKEN_PATTERN)],
    user: CurrentUser,
    settings: SettingsDep,
) -> FileResponse:
    """The preview's MP4 (404 until it is ready, after it expired, or for anyone else)."""
    path = previews.video_file(settings.media_dir, token=token, user_id=user.id)
    return FileResponse(path, media_type="video/mp4", headers={"Cache-Control": "private"})
