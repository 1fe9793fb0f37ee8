"""Annotations: sentences at a playback time of a clip (segments: ``app.annotation.segments``).

Access rules: annotators (and above) write them; annotators read only their own, researchers
and admins read all. Only the author or an admin may change or delete one. Touching another
user's annotation is ``NotYours`` (403), not 404: ids are sequential, so hiding existence would
protect nothing, and a 403 tells an API client the id is right but the permission is missing.
The content of another's annotation is never returned to an annotator.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from typing import Any, cast

from sqlalchemy import Table, bindparam, insert, select
from sqlalchemy.orm import Session

from app import metrics
from app.annotation.drafts import (
    DraftMode,
    Provenance,
    draft_at,
    provenance_after_edit,
    provenance_of,
)
from app.annotation.models import Annotation, AnnotationEvent
from app.annotation.quality import check_sentence, normalise_subject, require_good_sentence
from app.annotation.schemas import (
    AnnotationCreate,
    AnnotationPublic,
    AnnotationUpdate,
    DraftPublic,
    SentenceCheckPublic,
)
from app.clips import service as clip_service
from app.clips.models import Clip
from app.db import get_or_404, sqlite_writer, utcnow
from app.db_driver import DriverConnection
from app.errors import AppError, Conflict, InvalidInput, NotFound
from app.users.models import User

log = logging.getLogger(__name__)

MAX_SUBJECT_CHARS = 64  # the column's width
MAX_LIST_LIMIT = 1000


class NotYours(AppError):
    """The object exists but belongs to another user (403)."""

    # TODO: move to app/errors.py as a shared Forbidden once its owner adds one.
    status_code = 403


# --- sentences ---------------------------------------------------------------------------------
def check(*, sentence: str, max_chars: int, min_words: int) -> SentenceCheckPublic:
    """The quality verdict the annotation page shows before submission."""
    result = check_sentence(sentence, max_chars=max_chars, min_words=min_words)
    return SentenceCheckPublic(ok=result.ok, sentence=result.sentence, problems=result.problems)


# --- annotations -------------------------------------------------------------------------------
def _check_time(time_s: float, clip_id: int, duration_s: float) -> float:
    if not math.isfinite(time_s) or not 0.0 <= time_s <= duration_s:
        raise InvalidInput(
            f"time_s {time_s!r} is outside clip {clip_id}: give a time between 0 and "
            f"{duration_s:g} s"
        )
    return float(time_s)


def annotation_fields(annotation: Annotation, annotator: str) -> dict[str, Any]:
    """An annotation's public fields (``AnnotationPublic``'s), for it and the shapes built on it
    (the review queue's items): one list of fields, not one per answer."""
    return {
        "id": annotation.id,
        "clip_id": annotation.clip_id,
        "annotator_id": annotation.annotator_id,
        "annotator": annotator,
        "time_s": annotation.time_s,
        "subject": annotation.subject,
        "sentence": annotation.sentence,
        "status": annotation.status,
        "review_reason": annotation.review_reason,
        "reviewed_at": annotation.reviewed_at,
        "provenance": cast(Provenance, annotation.provenance),
        "draft_model": annotation.draft_model,
        "created_at": annotation.created_at,
        "updated_at": annotation.updated_at,
    }


def _annotation_public(annotation: Annotation, annotator: str) -> AnnotationPublic:
    return AnnotationPublic(**annotation_fields(annotation, annotator))


def user_names(session: Session, user_ids: Iterable[int]) -> dict[int, str]:
    ids = sorted(set(user_ids))
    if not ids:
        return {}
    return dict(session.execute(select(User.id, User.name).where(User.id.in_(ids))).all())


def _get_annotation(session: Session, annotation_id: int) -> Annotation:
    return get_or_404(session, Annotation, annotation_id, "annotation")


def _require_change_right(annotation: Annotation, user: User) -> None:
    if annotation.annotator_id != user.id and not user.has_role("admin"):
        raise NotYours(
            f"annotation {annotation.id} belongs to another annotator; you may change only your own"
        )


# Counts one submission against the submitter's rate limit (raises RateLimited when over it),
# inside the given connection's transaction when the limiter can count there.
CountSubmission = Callable[[DriverConnection], None]


def create_annotation(
    *,
    connection: DriverConnection,
    clip_id: int,
    annotator: User,
    annotation_in: AnnotationCreate,
    max_chars: int,
    min_words: int,
    count: CountSubmission | None = None,
) -> AnnotationPublic:
    """Store a sentence written at ``time_s`` of a clip, after the quality checks.

    The busiest write there is, so it is a few Core statements on the driver's connection
    (:mod:`app.db_driver`), not the ORM's unit of work: the clip's duration (404 if there is no
    such clip), ``count`` (the rate limit), one INSERT ... RETURNING id (the counters' and the
    search index's triggers run inside it), one commit for both. Every
    submission is counted, refused ones too, and the limit comes first: over it, the answer is
    429 whatever else is wrong. The count is taken after the checks, so the write transaction
    (SQLite's one writer) spans only the count, the insert and the commit.
    """
    try:
        duration_s = connection.scalar(_CLIP_DURATION, {"clip_id": clip_id})
        if duration_s is None:
            raise NotFound(f"clip {clip_id} not found")
        time_s = _check_time(annotation_in.time_s, clip_id, duration_s)
        subject = normalise_subject(annotation_in.subject, max_chars=MAX_SUBJECT_CHARS)
        sentence = require_good_sentence(
            annotation_in.sentence, max_chars=max_chars, min_words=min_words
        )
        draft = annotation_in.draft
        draft_model = None if draft is None else draft.model_version
        provenance = provenance_of(
            sentence,
            draft=None if draft is None else draft.sentence,
            started_from_draft=draft is not None and draft.started_from_draft,
            own_sentence=None if draft is None else draft.own_sentence,
        )
    except AppError:
        if count is not None:
            with sqlite_writer(connection.engine):
                count(connection)  # over the limit: RateLimited instead, nothing counted
                connection.commit()  # a refused sentence still counts
        raise
    now = utcnow()
    values = {
        "clip_id": clip_id,
        "annotator_id": annotator.id,
        "time_s": time_s,
        "subject": subject,
        "sentence": sentence,
        "status": "pending",
        "provenance": provenance,
        "draft_model": draft_model,
        "created_at": now,
        "updated_at": now,
    }
    with sqlite_writer(connection.engine):  # from the count to the commit
        if count is not None:
            count(connection)
        new_id = int(connection.scalar(_INSERT_ANNOTATION, values))
        connection.commit()
    metrics.instruments().annotations_created.inc()
    log.debug("annotation %d on clip %d by %s", new_id, clip_id, annotator.name)
    return AnnotationPublic(
        id=new_id,
        clip_id=clip_id,
        annotator_id=annotator.id,
        annotator=annotator.name,
        time_s=time_s,
        subject=subject,
        sentence=sentence,
        status="pending",
        review_reason=None,
        reviewed_at=None,
        provenance=provenance,
        draft_model=draft_model,
        created_at=now,
        updated_at=now,
    )


# Built once (a statement's construction and cache key cost more than its execution here).
_ANNOTATIONS = cast(Table, Annotation.__table__)
_CLIPS = cast(Table, Clip.__table__)
_CLIP_DURATION = select(_CLIPS.c.duration_s).where(_CLIPS.c.id == bindparam("clip_id"))
SUBMITTED_COLUMNS = (
    "clip_id",
    "annotator_id",
    "time_s",
    "subject",
    "sentence",
    "status",
    "provenance",
    "draft_model",
    "created_at",
    "updated_at",
)
_INSERT_ANNOTATION = (
    insert(_ANNOTATIONS)
    .values({name: bindparam(name) for name in SUBMITTED_COLUMNS})
    .returning(_ANNOTATIONS.c.id)
)


def list_clip_annotations(
    *,
    session: Session,
    clip_id: int,
    user: User,
    annotator: str | None = None,
    offset: int = 0,
    limit: int = 100,
) -> list[AnnotationPublic]:
    """A clip's annotations by id: an annotator's own, or (researchers, admins) everyone's,
    optionally only those of the user named ``annotator``."""
    clip_service.get(session=session, clip_id=clip_id)
    if offset < 0 or not 1 <= limit <= MAX_LIST_LIMIT:
        raise InvalidInput(f"need offset >= 0 and 1 <= limit <= {MAX_LIST_LIMIT}")
    query = (
        select(Annotation, User.name)
        .join(User, User.id == Annotation.annotator_id)
        .where(Annotation.clip_id == clip_id)
    )
    if not user.has_role("researcher"):
        if annotator is not None and annotator != user.name:
            raise NotYours("annotators see only their own annotations")
        query = query.where(Annotation.annotator_id == user.id)
    elif annotator is not None:
        query = query.where(User.name == annotator)
    rows = session.execute(query.order_by(Annotation.id).offset(offset).limit(limit))
    return [_annotation_public(annotation, name) for annotation, name in rows]


def get_annotation(*, session: Session, annotation_id: int, user: User) -> AnnotationPublic:
    annotation = _get_annotation(session, annotation_id)
    if annotation.annotator_id != user.id and not user.has_role("researcher"):
        raise NotYours(
            f"annotation {annotation_id} belongs to another annotator; annotators see only "
            "their own"
        )
    names = user_names(session, [annotation.annotator_id])
    return _annotation_public(annotation, names.get(annotation.annotator_id, "?"))


def update_annotation(
    *,
    session: Session,
    annotation_id: int,
    user: User,
    annotation_in: AnnotationUpdate,
    max_chars: int,
    min_words: int,
) -> AnnotationPublic:
    """Change one's own annotation (admins: anyone's); a new sentence is checked again.

    A changed annotation is pending review again: a verdict on the old text does not hold for
    the new one (and a rejected sentence, once fixed, goes back to the reviewers).
    """
    annotation = _get_annotation(session, annotation_id)
    _require_change_right(annotation, user)
    before = (annotation.time_s, annotation.subject, annotation.sentence)
    status_before = annotation.status
    if annotation_in.time_s is not None:
        clip = clip_service.get(session=session, clip_id=annotation.clip_id)
        annotation.time_s = _check_time(annotation_in.time_s, clip.id, clip.duration_s)
    if annotation_in.subject is not None:
        annotation.subject = normalise_subject(annotation_in.subject, max_chars=MAX_SUBJECT_CHARS)
    if annotation_in.sentence is not None:
        annotation.sentence = require_good_sentence(
            annotation_in.sentence, max_chars=max_chars, min_words=min_words
        )
        annotation.provenance = provenance_after_edit(
            annotation.provenance, before[2], annotation.sentence
        )
    if (annotation.time_s, annotation.subject, annotation.sentence) != before:
        annotation.status = "pending"
        annotation.review_reason = None
        annotation.reviewed_by = None
        annotation.reviewed_at = None
        # In the history: the author's change of a rejected sentence is its fix.
        fixed = status_before == "rejected" and user.id == annotation.annotator_id
        changed_text = annotation.sentence != before[2]
        session.add(
            AnnotationEvent(
                annotation_id=annotation.id,
                kind="fixed" if fixed else "edited",
                actor_id=user.id,
                old_status=status_before,
                new_status="pending",
                old_sentence=before[2] if changed_text else None,
                new_sentence=annotation.sentence if changed_text else None,
            )
        )
    session.commit()
    names = user_names(session, [annotation.annotator_id])
    return _annotation_public(annotation, names.get(annotation.annotator_id, "?"))


def read_draft(
    *, session: Session, clip_id: int, time_s: float, subject: str | None, mode: DraftMode
) -> DraftPublic:
    """The active model's draft for the motion at ``time_s`` of a clip (the worker's stored
    timeline); Conflict while drafts are off, NotFound while the clip has none."""
    if mode == "off":
        raise Conflict("model drafts are off: an admin can turn them on in the Admin page")
    clip = clip_service.get(session=session, clip_id=clip_id)
    time_s = _check_time(time_s, clip.id, clip.duration_s)
    draft = draft_at(clip.drafts, time_s, subject)
    if draft is None or clip.uncertainty_model is None:
        raise NotFound(
            f"clip {clip_id} has no model draft at {time_s:g} s yet: the worker drafts each "
            "clip once a model is active (and leaves out sentences too few annotators wrote)"
        )
    return DraftPublic(
        sentence=draft.sentence,
        probability=round(draft.probability, 4),
        start_s=round(draft.start_s, 3),
        end_s=round(draft.end_s, 3),
        model_version=clip.uncertainty_model,
        mode=mode,
    )


def delete_annotation(*, session: Session, annotation_id: int, user: User) -> None:
    """Delete one's own annotation (admins: anyone's); its segment links go with it."""
    annotation = _get_annotation(session, annotation_id)
    _require_change_right(annotation, user)
    session.delete(annotation)
    session.commit()


# --- segments ----------------------------------------------------------------------------------
