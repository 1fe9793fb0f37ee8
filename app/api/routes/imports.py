"""Importing annotations from other tools (researchers and admins): a dry run, then a commit."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request, Response, status
from pydantic import BaseModel, Field

from app.api.uploads import Upload, multipart_body, read_file_upload
from app.auth import ResearcherUser
from app.bounds import TEXT_PATTERN, check_text
from app.deps import SessionDep, SettingsDep
from app.errors import InvalidInput
from app.interchange import service as import_service
from app.routing import UPLOAD, GuardedRoute, body_limit
from app.training import triggers as run_triggers

router = APIRouter(route_class=GuardedRoute)

_FIELDS = frozenset({"format", "namespace", "commit", "keep_status", "tiers"})
_IMPORT_BODY = multipart_body(
    "the annotations: one file, or a zip of the format's layout"
    " (with the motion files, to create clips the database lacks)",
    {
        "format": {"type": "string", "enum": list(import_service.IMPORT_FORMATS)},
        "tiers": {
            "type": "string",
            "maxLength": 1000,
            "pattern": TEXT_PATTERN,
            "description": "ELAN: the tiers whose annotations are sentences, "
            "comma-separated (default: every tier but 'segments')",
        },
        "namespace": {
            "type": "string",
            "maxLength": import_service.NAMESPACE_MAX_CHARS,
            "pattern": r"^[A-Za-z0-9-]+$",
            "description": "annotator ids become '<namespace>:<id>' (default: the format's name)",
        },
        "commit": {
            "type": "boolean",
            "default": False,
            "description": "false: a dry run that says what would happen; true: "
            "do it, all or nothing",
        },
        "keep_status": {
            "type": "boolean",
            "default": False,
            "description": "keep the review status a pairs CSV gives (otherwise "
            "every sentence starts pending)",
        },
    },
    required=("file", "format"),
)


class RefusalPublic(BaseModel):
    where: str
    reason: str


class ImportSummaryPublic(BaseModel):
    format: str
    filename: str
    committed: bool = Field(description="False: a dry run; nothing was written")
    clips_matched: list[str]
    clips_created: list[str] = Field(description="Made from the motion files the archive holds")
    clips_unmatched: list[str]
    n_sentences: int = Field(description="New sentences")
    n_sentences_present: int = Field(description="Already here, from an earlier import")
    n_segments: int
    n_segments_present: int
    n_links: int
    annotators: list[str] = Field(description="Namespaced annotator ids new to this instance")
    n_refused: int
    refused: list[RefusalPublic] = Field(description="The first 200 rows refused, with why")


def _flag(value: Any, name: str) -> bool:
    text = "" if value is None else str(value).strip().lower()
    if text in {"", "false", "0", "off", "no"}:
        return False
    if text in {"true", "1", "on", "yes"}:
        return True
    raise InvalidInput(f"{name} must be true or false (got {value!r})")


async def read_import_upload(
    request: Request, _user: ResearcherUser, settings: SettingsDep
) -> Upload:
    """The multipart ``file`` and its fields, the file held to the upload limit (after the role
    check)."""
    return await read_file_upload(
        request, max_bytes=settings.upload_max_bytes, default_name="import", fields=_FIELDS
    )


@router.post(
    "/import",
    openapi_extra={"requestBody": _IMPORT_BODY},
    responses={201: {"model": ImportSummaryPublic, "description": "Imported (commit=true)"}},
)
@body_limit(UPLOAD)
def import_annotations(
    user: ResearcherUser,
    upload: Annotated[Upload, Depends(read_import_upload)],
    session: SessionDep,
    settings: SettingsDep,
    response: Response,
) -> ImportSummaryPublic:
    """Bring in sentences (and segments) from a KIT, HumanML3D, ELAN or pairs CSV file: a dry run
    (200) lists the clips matched and unmatched, the sentences and segments new and already
    here, and every row refused with the reason; ``commit=true`` (201) writes it all in one
    transaction, or nothing."""
    format_name = (upload.fields.get("format") or "").strip()
    formats = import_service.IMPORT_FORMATS
    if format_name not in formats:
        raise InvalidInput(f"format must be one of {', '.join(formats)} (got {format_name!r})")
    tiers = upload.fields.get("tiers")
    if tiers is not None:
        try:
            check_text(tiers)
        except ValueError as e:
            raise InvalidInput(f"tiers: {e}") from None
    commit = _flag(upload.fields.get("commit"), "commit")
    summary = import_service.import_annotations(
        session=session,
        media_dir=settings.media_dir,
        data=upload.data,
        filename=upload.filename,
        options=import_service.ImportOptions(
            format=format_name,
            namespace=upload.fields.get("namespace") or format_name,
            subject_words=settings.subject_words,
            max_chars=settings.sentence_max_chars,
            min_words=settings.sentence_min_words,
            keep_status=_flag(upload.fields.get("keep_status"), "keep_status"),
            limits=settings.bvh_limits,
            tiers=None if not tiers else tuple(t for t in tiers.split(",") if t.strip()),
        ),
        commit=commit,
        imported_by=user.id,
        on_links_changed=run_triggers.auto_run_trigger(settings.auto_train_threshold),
    )
    if summary.committed:
        response.status_code = status.HTTP_201_CREATED
    return ImportSummaryPublic.model_validate(summary, from_attributes=True)
