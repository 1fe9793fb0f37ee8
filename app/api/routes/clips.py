"""Motion clips: upload (validated BVH, deduplicated), browse and search, rendered media."""

from __future__ import annotations

import mimetypes
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Request, Response, status
from fastapi.responses import FileResponse

from app.annotation import clip_library
from app.api.uploads import Upload, multipart_body, read_file_upload
from app.auth import AdminUser, AnnotatorUser, ResearcherUser
from app.bounds import MAX_DB_INT, DbInt, Text
from app.clips import service as clip_service
from app.clips.models import Clip
from app.clips.schemas import ClipPublic, ClipReport
from app.deps import SessionDep, SettingsDep
from app.routing import UPLOAD, GuardedRoute, body_limit
from app.users.models import User

router = APIRouter(route_class=GuardedRoute)

# A clip's video and poster: the signed-in browser may keep them and asks again with the
# ETag each time (a 304 when unchanged; a render again changes them); no shared cache keeps
# them. (Every other authenticated answer is no-store: HttpEdge.)
PRIVATE_MEDIA = {"Cache-Control": "private, no-cache"}

# Room for the multipart framing (boundaries, part headers, a few small fields) on top of the
# file itself; the file's own bytes are then held to the limit exactly.
_UPLOAD_BODY = multipart_body(
    "a BVH file, or HumanML3D joint positions (.npy: frames x 22 x 3, 20 fps, y up)"
)


async def read_upload(request: Request, _user: ResearcherUser, settings: SettingsDep) -> Upload:
    """The multipart ``file`` field, read under the size limit (after the role check)."""
    return await read_file_upload(
        request, max_bytes=settings.upload_max_bytes, default_name="clip.bvh"
    )


def _own_only(user: User) -> int | None:
    """Whose sentences a clip's ``n_annotations`` counts for ``user``: an annotator's own."""
    return None if user.has_role("researcher") else user.id


def _public(session: SessionDep, clip: Clip) -> ClipPublic:
    return clip_library.publish(session=session, clips=[clip])[0]


@router.post(
    "/clips",
    status_code=status.HTTP_201_CREATED,
    openapi_extra={"requestBody": _UPLOAD_BODY},
    responses={200: {"model": ClipPublic, "description": "The same file was uploaded before"}},
)
@body_limit(UPLOAD)
def create_clip(
    user: ResearcherUser,
    upload: Annotated[Upload, Depends(read_upload)],
    session: SessionDep,
    settings: SettingsDep,
    response: Response,
) -> ClipPublic:
    """Upload one BVH file (201), or get the existing clip for a file seen before (200)."""
    clip, created = clip_service.create_from_upload(
        session=session,
        media_dir=settings.media_dir,
        filename=upload.filename,
        data=upload.data,
        uploaded_by=user.id,
        limits=settings.bvh_limits,
    )
    if not created:
        response.status_code = status.HTTP_200_OK
    return _public(session, clip)


@router.get("/clips")
def read_clips(
    user: AnnotatorUser,
    session: SessionDep,
    response: Response,
    q: Annotated[Text | None, Query(max_length=200)] = None,
    render_status: Annotated[
        str | None,
        Query(json_schema_extra={"enum": ["failed", "pending", "ready", "rendering"]}),
    ] = None,
    flagged: Annotated[
        bool, Query(description="Only clips several annotators reported as broken")
    ] = False,
    offset: Annotated[int, Query(ge=0, le=MAX_DB_INT)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    order: Annotated[
        Literal["oldest", "uncertain"],
        Query(description="oldest first, or the clips the active model is least sure of first"),
    ] = "oldest",
) -> list[ClipPublic]:
    """List clips, oldest first (or ``order=uncertain``); ``q`` keeps clips whose sentences
    contain every word (an annotator's own sentences, or the clip's name; researchers search
    everyone's).

    The number of matching clips is in the X-Total-Count header; a word search counts up to
    1,000, and ``X-Total-Count-At-Least: true`` says there are more.
    """
    found = clip_library.search(
        session=session,
        q=q,
        render_status=render_status,
        flagged=flagged,
        offset=offset,
        limit=limit,
        order=order,
        # Annotators search only their own sentences (and clip names); others search all.
        annotator_id=None if user.has_role("researcher") else user.id,
    )
    response.headers["X-Total-Count"] = str(found.total)
    if found.at_least:
        response.headers["X-Total-Count-At-Least"] = "true"
    return clip_library.publish(session=session, clips=found.clips, annotator_id=_own_only(user))


@router.get("/clips/{clip_id}")
def read_clip(user: AnnotatorUser, session: SessionDep, clip_id: DbInt) -> ClipPublic:
    """One clip (annotators: ``n_annotations`` counts their own sentences)."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    return clip_library.publish(session=session, clips=[clip], annotator_id=_own_only(user))[0]


@router.get("/clips/{clip_id}/reports", response_model=list[ClipReport])
def read_clip_reports(
    _user: ResearcherUser, session: SessionDep, clip_id: DbInt
) -> list[ClipReport]:
    """What annotators said when they skipped the clip (reason, comment), newest first."""
    return clip_library.list_reports(session=session, clip_id=clip_id)


@router.post("/clips/{clip_id}/reports/clear")
def clear_clip_reports(_user: ResearcherUser, session: SessionDep, clip_id: DbInt) -> ClipPublic:
    """Mark the clip's broken-video reports as dealt with: the flag goes until new ones come."""
    return clip_library.clear_reports(session=session, clip_id=clip_id)


@router.get(
    "/clips/{clip_id}/video",
    response_class=FileResponse,
    responses={200: {"content": {"video/mp4": {}}}, 206: {"description": "A byte range"}},
)
def read_clip_video(
    _user: AnnotatorUser, session: SessionDep, settings: SettingsDep, clip_id: DbInt
) -> FileResponse:
    """The clip's rendered MP4 (H.264); supports HTTP Range requests for seeking."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    path = clip_service.media_file(media_dir=settings.media_dir, clip=clip, kind="video")
    return FileResponse(path, media_type="video/mp4", headers=PRIVATE_MEDIA)


@router.get(
    "/clips/{clip_id}/poster",
    response_class=FileResponse,
    responses={200: {"content": {"image/jpeg": {}, "image/png": {}}}},
)
def read_clip_poster(
    _user: AnnotatorUser, session: SessionDep, settings: SettingsDep, clip_id: DbInt
) -> FileResponse:
    """The clip's poster image (a still of the rendered figure)."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    path = clip_service.media_file(media_dir=settings.media_dir, clip=clip, kind="poster")
    media_type = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
    return FileResponse(path, media_type=media_type, headers=PRIVATE_MEDIA)


@router.get(
    "/clips/{clip_id}/bvh",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def read_clip_bvh(
    _user: AnnotatorUser, session: SessionDep, settings: SettingsDep, clip_id: DbInt
) -> FileResponse:
    """The clip's BVH file as uploaded (e.g. to describe a library clip)."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    path = clip_service.media_file(media_dir=settings.media_dir, clip=clip, kind="bvh")
    # A joint-position upload (.npy) is stored as the BVH of its positions: named so.
    name = f"{clip.name}.bvh" if clip_service.is_positions_file(clip.name) else clip.name
    return FileResponse(path, media_type="application/octet-stream", filename=name)


@router.delete("/clips/{clip_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_clip(
    _admin: AdminUser, session: SessionDep, settings: SettingsDep, clip_id: DbInt
) -> None:
    """Delete a clip with its annotations, segments and media files."""
    clip_service.delete(session=session, media_dir=settings.media_dir, clip_id=clip_id)
