"""Dataset exports (admin): the pairs CSV, HumanML3D texts and KIT-ML annotations."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse

from app.annotation.pairs import parse_statuses
from app.api.deps import AdminUser, SessionDep
from app.export import service as export_service

router = APIRouter()


def _attachment(filename: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{filename}"'}


@router.get(
    "/export/dataset.csv",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/csv": {}}}},
)
def export_dataset_csv(
    session: SessionDep,
    _admin: AdminUser,
    status: Annotated[
        str | None,
        Query(
            max_length=100,
            description="Review statuses to export, comma-separated (pending, approved, "
            "rejected) or 'all'; default: all but rejected",
        ),
    ] = None,
) -> StreamingResponse:
    """Every (segment, sentence) pair in the learner's pairs format, plus ids and timestamps."""
    chunks = export_service.dataset_csv(session=session, statuses=parse_statuses(status))
    return StreamingResponse(
        chunks, media_type="text/csv; charset=utf-8", headers=_attachment("motionscribe-pairs.csv")
    )


@router.get(
    "/export/humanml3d.zip",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/zip": {}}}},
)
def export_humanml3d(session: SessionDep, _admin: AdminUser) -> StreamingResponse:
    """The sentences in the HumanML3D text layout (one caption#tokens#start#end file a segment)."""
    archive = export_service.humanml3d_zip(session=session)
    return StreamingResponse(
        export_service.file_chunks(archive),
        media_type="application/zip",
        headers=_attachment("motionscribe-humanml3d.zip"),
    )


@router.get(
    "/export/kit.zip",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/zip": {}}}},
)
def export_kit(session: SessionDep, _admin: AdminUser) -> StreamingResponse:
    """The sentences in the KIT Motion-Language layout (annotations and meta JSON a segment)."""
    archive = export_service.kit_zip(session=session)
    return StreamingResponse(
        export_service.file_chunks(archive),
        media_type="application/zip",
        headers=_attachment("motionscribe-kit.zip"),
    )
