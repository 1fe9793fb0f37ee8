"""Dataset exports (admin): the pairs CSV, HumanML3D texts and KIT-ML annotations."""

from __future__ import annotations

import dataclasses
import re
from datetime import date, datetime
from typing import IO, Annotated, Any, Literal

from fastapi import APIRouter, Depends, Query
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, BeforeValidator

from app.annotation.pair_rows import STATUSES_PATTERN, PairSelection, parse_selection
from app.auth import AdminUser
from app.bounds import Text
from app.deps import SessionDep, SettingsDep
from app.export import service as export_service
from app.routing import GuardedRoute

router = APIRouter(route_class=GuardedRoute)


def _attachment(filename: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{filename}"'}


# How every archive export is declared and answered: a zip streamed in chunks, as a download.
ZIP_ROUTE: dict[str, Any] = {
    "response_class": StreamingResponse,
    "responses": {200: {"content": {"application/zip": {}}}},
}


def _zip(archive: IO[bytes], filename: str) -> StreamingResponse:
    return StreamingResponse(
        export_service.file_chunks(archive),
        media_type="application/zip",
        headers=_attachment(filename),
    )


StatusQuery = Annotated[
    str | None,
    Query(
        max_length=100,
        # Stated for the schema; parse_statuses follows it and says what is wrong.
        json_schema_extra={"pattern": STATUSES_PATTERN},
        description="Review statuses to export, comma-separated (pending, approved, "
        "rejected) or 'all'; default: all but rejected",
    ),
]
IncludeQuery = Annotated[
    Literal["linked", "unlinked"] | None,
    Query(description="'unlinked': also the sentences no segment links yet, as whole-clip rows"),
]


def _include_unlinked(include: str | None) -> bool:
    return include == "unlinked"


# A date (2026-12-01) or an ISO date and time; pydantic checks the calendar.
ISO_MOMENT_PATTERN = r"^\d{4}-\d{2}-\d{2}([T ].*)?$"


def _iso_only(value: object) -> object:
    # Pydantic reads "0.5" as a Unix time; a date here is written the ISO way only.
    if isinstance(value, str) and not re.fullmatch(ISO_MOMENT_PATTERN, value):
        raise ValueError("give a date (2026-12-01) or an ISO date and time")
    return value


IsoMoment = Annotated[date | datetime, BeforeValidator(_iso_only)]


def export_selection(
    status: StatusQuery = None,
    annotator: Annotated[
        Text | None,
        Query(max_length=1000, description="Only these annotators' sentences (names, commas)"),
    ] = None,
    since: Annotated[
        IsoMoment | None,
        Query(
            description="Written on or after this date (2026-12-01, UTC) or date and time",
            json_schema_extra={"pattern": ISO_MOMENT_PATTERN},
        ),
    ] = None,
    until: Annotated[
        IsoMoment | None,
        Query(
            description="Written up to this date (that day included) or before this time",
            json_schema_extra={"pattern": ISO_MOMENT_PATTERN},
        ),
    ] = None,
) -> PairSelection:
    """Which sentences every export reads, from its query (422 for a bad value)."""
    return parse_selection(status=status, annotator=annotator, since=since, until=until)


SelectionDep = Annotated[PairSelection, Depends(export_selection)]
PartQuery = Annotated[
    Literal["train", "val", "test"] | None,
    Query(description="Only the clips of this part of the train/val/test split (by clip)"),
]


class ExportSummaryPublic(BaseModel):
    sentences: int
    segments: int
    clips: int
    annotators: int


@router.get("/export/summary")
def export_summary(
    session: SessionDep,
    _admin: AdminUser,
    selection: SelectionDep,
    include: IncludeQuery = None,
    part: PartQuery = None,
) -> ExportSummaryPublic:
    """How many sentences, segments, clips and annotators the pairs export holds with these
    choices (the same query parameters as the exports; 422 for a bad one)."""
    counts = export_service.summary(
        session=session, selection=selection, include_unlinked=_include_unlinked(include), part=part
    )
    return ExportSummaryPublic(**dataclasses.asdict(counts))


@router.get(
    "/export/dataset.csv",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/csv": {}}}},
)
def export_dataset_csv(
    session: SessionDep,
    _admin: AdminUser,
    selection: SelectionDep,
    include: IncludeQuery = None,
    part: PartQuery = None,
) -> StreamingResponse:
    """Every (segment, sentence) pair in the learner's pairs format, plus ids and timestamps;
    by default every sentence not rejected (pending ones too)."""
    chunks = export_service.dataset_csv(
        session=session,
        selection=selection,
        include_unlinked=_include_unlinked(include),
        part=part,
    )
    return StreamingResponse(
        chunks, media_type="text/csv; charset=utf-8", headers=_attachment("motionscribe-pairs.csv")
    )


@router.get("/export/dataset.zip", **ZIP_ROUTE)
def export_dataset_zip(
    session: SessionDep,
    settings: SettingsDep,
    _admin: AdminUser,
    selection: SelectionDep,
    include: IncludeQuery = None,
    part: PartQuery = None,
) -> StreamingResponse:
    """pairs.csv and the BVH clips it names: unzip, then train or evaluate on it as it is."""
    archive = export_service.dataset_zip(
        session=session,
        media_dir=settings.media_dir,
        selection=selection,
        include_unlinked=_include_unlinked(include),
        part=part,
    )
    return _zip(archive, "motionscribe-dataset.zip")


@router.get("/export/humanml3d.zip", **ZIP_ROUTE)
def export_humanml3d(
    session: SessionDep,
    settings: SettingsDep,
    _admin: AdminUser,
    selection: SelectionDep,
    part: PartQuery = None,
    split: Annotated[
        str | None,
        Query(
            max_length=50,
            json_schema_extra={"pattern": export_service.SPLIT_PATTERN},
            description="train,val,test shares by clip, e.g. 80,5,15 (HumanML3D's, the default)",
        ),
    ] = None,
) -> StreamingResponse:
    """The segments in HumanML3D's layout: six-digit ids, 20 fps frames, train/val/test."""
    archive = export_service.humanml3d_zip(
        session=session,
        media_dir=settings.media_dir,
        shares=export_service.parse_split(split),
        selection=selection,
        part=part,
    )
    return _zip(archive, "motionscribe-humanml3d.zip")


@router.get("/export/kit.zip", **ZIP_ROUTE)
def export_kit(
    session: SessionDep,
    settings: SettingsDep,
    _admin: AdminUser,
    selection: SelectionDep,
    part: PartQuery = None,
) -> StreamingResponse:
    """The sentences in the KIT Motion-Language layout (annotations and meta JSON a segment),
    with the clips' BVHs under ``clips/<id>-<name>.bvh`` as the meta files name them."""
    archive = export_service.kit_zip(
        session=session, media_dir=settings.media_dir, selection=selection, part=part
    )
    return _zip(archive, "motionscribe-kit.zip")


@router.get("/export/elan.zip", **ZIP_ROUTE)
def export_elan(
    session: SessionDep,
    settings: SettingsDep,
    _admin: AdminUser,
    selection: SelectionDep,
    part: PartQuery = None,
) -> StreamingResponse:
    """One ELAN ``.eaf`` per clip (a tier of segments, one of sentences per annotator, times
    exact to the frame), with each clip's rendered video linked beside it and its BVH."""
    archive = export_service.elan_zip(
        session=session, media_dir=settings.media_dir, selection=selection, part=part
    )
    return _zip(archive, "motionscribe-elan.zip")


@router.get("/export/label-studio.zip", **ZIP_ROUTE)
def export_label_studio(
    session: SessionDep,
    settings: SettingsDep,
    _admin: AdminUser,
    selection: SelectionDep,
    part: PartQuery = None,
) -> StreamingResponse:
    """Label Studio tasks (a video per clip: each annotator's segments as timeline regions with
    their sentences, the active model's timeline as predictions), its labeling config, the
    videos and the BVHs."""
    archive = export_service.label_studio_zip(
        session=session, media_dir=settings.media_dir, selection=selection, part=part
    )
    return _zip(archive, "motionscribe-label-studio.zip")
