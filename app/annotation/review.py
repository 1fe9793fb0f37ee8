"""Review of sentences by researchers: approve or reject (with a reason), one by one or in bulk.

Every annotation is ``pending`` until reviewed. A rejected sentence stays in the database (its
author sees it with the reason and may fix it, which makes it pending again) but is left out of
training and of every export by default (``app.annotation.pair_rows.list_pairs``). Bulk review picks
sentences by ids, by annotator and by the agreement flags of ``app.stats`` (an annotator whose
sentences agree much less than the others' with the rest of the crowd), so a flag can be acted on.

The flags are computed by ``app.stats`` (which reads annotation's tables); this module takes them
as an ``agreement_flags`` callable the route passes in, called only when they are needed, so
annotation does not import the statistics back.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sqlalchemy import ColumnElement, func, insert, select, update
from sqlalchemy.orm import Session

from app.annotation.models import (
    REVIEW_STATUSES,
    REVIEW_VERDICTS,
    Annotation,
    AnnotationEvent,
)
from app.annotation.schemas import (
    AnnotationEventPublic,
    AnnotationListItem,
    AnnotationPublic,
    BulkReviewCreate,
    BulkReviewPublic,
    FlaggedAnnotator,
    ReviewSummary,
)
from app.annotation.service import MAX_LIST_LIMIT, NotYours, annotation_fields, get_annotation
from app.clips.models import Clip
from app.clips.schemas import clip_video_url
from app.db import get_or_404, utcnow
from app.errors import Conflict, InvalidInput, NotFound
from app.users.models import User

log = logging.getLogger(__name__)

MAX_REASON_CHARS = 500
MAX_BULK_IDS = 1000
UPDATE_CHUNK = 500
AGREEMENT_FLAGS = frozenset({"low agreement", "far timestamps"})

AgreementFlags = dict[str, list[str]]
"""{annotator name: agreement flags} for the annotators that have any."""
FlagSource = Callable[[], AgreementFlags]
"""Computes the current agreement flags (``app.stats.service.annotator_flags`` at the edge)."""


def _check_verdict(verdict: str, reason: str | None) -> str | None:
    """The reason to store (whitespace-normalised), or InvalidInput saying what is wrong."""
    if verdict not in REVIEW_VERDICTS:
        raise InvalidInput(f"verdict must be 'approved' or 'rejected' (got {verdict!r})")
    text = " ".join((reason or "").split()) or None
    if verdict == "rejected" and text is None:
        raise InvalidInput("give a reason when rejecting: the annotator sees it and can fix it")
    if text is not None and len(text) > MAX_REASON_CHARS:
        raise InvalidInput(
            f"the reason has {len(text)} characters; shorten it to at most {MAX_REASON_CHARS}"
        )
    return text


def review_annotation(
    *, session: Session, annotation_id: int, reviewer: User, verdict: str, reason: str | None
) -> AnnotationPublic:
    """Approve or reject one annotation (rejecting needs a reason)."""
    text = _check_verdict(verdict, reason)
    get_or_404(session, Annotation, annotation_id, "annotation")
    _apply_verdict(session, [annotation_id], reviewer=reviewer, verdict=verdict, reason=text)
    session.commit()
    session.expire_all()
    log.info("annotation %d %s by %s", annotation_id, verdict, reviewer.name)
    return get_annotation(session=session, annotation_id=annotation_id, user=reviewer)


def _apply_verdict(
    session: Session, ids: Sequence[int], *, reviewer: User, verdict: str, reason: str | None
) -> None:
    """Set the verdict of ``ids`` (in chunks: SQLite caps the parameters of one statement) and
    add it to each sentence's history.

    ``updated_at`` is kept: it says when the sentence was last written, which a review is not.
    """
    now = utcnow()
    for lo in range(0, len(ids), UPDATE_CHUNK):
        chunk = ids[lo : lo + UPDATE_CHUNK]
        before = {
            int(i): str(status)
            for i, status in session.execute(
                select(Annotation.id, Annotation.status).where(Annotation.id.in_(chunk))
            )
        }
        events = [
            {
                "annotation_id": i,
                "kind": verdict,
                "actor_id": reviewer.id,
                "old_status": before.get(i),
                "new_status": verdict,
                "reason": reason,
                "created_at": now,
            }
            for i in chunk
            if i in before
        ]
        if events:
            session.execute(insert(AnnotationEvent), events)
        session.execute(
            update(Annotation)
            .where(Annotation.id.in_(ids[lo : lo + UPDATE_CHUNK]))
            .values(
                status=verdict,
                review_reason=reason,
                reviewed_by=reviewer.id,
                reviewed_at=now,
                updated_at=Annotation.updated_at,
            )
            .execution_options(synchronize_session=False)
        )


def undo_verdict(*, session: Session, annotation_id: int, reviewer: User) -> AnnotationPublic:
    """Take back a sentence's verdict: pending again, as if never reviewed (the history keeps
    the verdict and its undoing). Conflict when it has no verdict."""
    annotation = get_or_404(session, Annotation, annotation_id, "annotation")
    if annotation.status == "pending":
        raise Conflict(f"annotation {annotation_id} has no verdict to undo: it is pending")
    session.add(
        AnnotationEvent(
            annotation_id=annotation.id,
            kind="verdict-undone",
            actor_id=reviewer.id,
            old_status=annotation.status,
            new_status="pending",
            reason=annotation.review_reason,
        )
    )
    annotation.status = "pending"
    annotation.review_reason = None
    annotation.reviewed_by = None
    annotation.reviewed_at = None
    session.commit()
    log.info("annotation %d: verdict undone by %s", annotation_id, reviewer.name)
    return get_annotation(session=session, annotation_id=annotation_id, user=reviewer)


def review_history(
    *, session: Session, annotation_id: int, user: User
) -> list[AnnotationEventPublic]:
    """Every verdict, undo, edit and fix of a sentence, oldest first (its author and
    researchers may read it)."""
    get_annotation(session=session, annotation_id=annotation_id, user=user)  # 404 / 403
    rows = session.execute(
        select(AnnotationEvent, User.name)
        .outerjoin(User, User.id == AnnotationEvent.actor_id)
        .where(AnnotationEvent.annotation_id == annotation_id)
        .order_by(AnnotationEvent.id)
    )
    return [
        AnnotationEventPublic(
            id=event.id,
            kind=event.kind,
            actor=name,
            old_status=event.old_status,
            new_status=event.new_status,
            reason=event.reason,
            old_sentence=event.old_sentence,
            new_sentence=event.new_sentence,
            created_at=event.created_at,
        )
        for event, name in rows
    ]


def _check_flag(flag: str) -> None:
    if flag not in AGREEMENT_FLAGS:
        raise InvalidInput(
            f"flag must be one of {', '.join(repr(f) for f in sorted(AGREEMENT_FLAGS))} "
            f"(got {flag!r})"
        )


def _check_status(status: str) -> None:
    if status not in REVIEW_STATUSES:
        raise InvalidInput(
            f"status must be one of {', '.join(sorted(REVIEW_STATUSES))} (got {status!r})"
        )


@dataclass(frozen=True)
class _Filters:
    where: list[ColumnElement[bool]]
    flags: AgreementFlags | None  # computed only when a flag was asked for


def _filters(
    session: Session,
    *,
    status: str | None,
    annotator: str | None,
    clip_id: int | None,
    flag: str | None,
    agreement_flags: FlagSource,
) -> _Filters:
    where: list[ColumnElement[bool]] = []
    if status is not None:
        _check_status(status)
        where.append(Annotation.status == status)
    if annotator is not None:
        where.append(User.name == annotator)
    if clip_id is not None:
        where.append(Annotation.clip_id == clip_id)
    flags = None
    if flag is not None:
        _check_flag(flag)
        flags = agreement_flags()
        where.append(User.name.in_(sorted(n for n, f in flags.items() if flag in f)))
    return _Filters(where, flags)


def list_for_review(
    *,
    session: Session,
    user: User,
    status: str | None = None,
    annotator: str | None = None,
    clip_id: int | None = None,
    flag: str | None = None,
    offset: int = 0,
    limit: int = 100,
    agreement_flags: FlagSource,
) -> tuple[list[AnnotationListItem], int]:
    """(one page, oldest first; the number matching) of annotations across clips.

    Annotators get only their own (``annotator`` may name only themselves; no ``flag``);
    researchers and admins everyone's, with each annotator's ``agreement_flags``.
    """
    if offset < 0 or not 1 <= limit <= MAX_LIST_LIMIT:
        raise InvalidInput(f"need offset >= 0 and 1 <= limit <= {MAX_LIST_LIMIT}")
    if not user.has_role("researcher"):
        if annotator is not None and annotator != user.name:
            raise NotYours("annotators see only their own annotations")
        if flag is not None:
            raise NotYours("agreement flags are for researchers")
        annotator = user.name
    filters = _filters(
        session,
        status=status,
        annotator=annotator,
        clip_id=clip_id,
        flag=flag,
        agreement_flags=agreement_flags,
    )
    base = (
        select(Annotation, User.name, Clip)
        .join(User, User.id == Annotation.annotator_id)
        .join(Clip, Clip.id == Annotation.clip_id)
        .where(*filters.where)
    )
    total = session.scalar(select(func.count()).select_from(base.subquery())) or 0
    rows = session.execute(base.order_by(Annotation.id).offset(offset).limit(limit)).all()
    reviewer_ids = {a.reviewed_by for a, _, _ in rows if a.reviewed_by is not None}
    reviewers = (
        dict(session.execute(select(User.id, User.name).where(User.id.in_(reviewer_ids))).all())
        if reviewer_ids
        else {}
    )
    flags = filters.flags
    if flags is None and user.has_role("researcher") and rows:
        flags = agreement_flags()
    items = []
    for annotation, name, clip in rows:
        items.append(
            AnnotationListItem(
                **annotation_fields(annotation, name),
                clip_name=clip.name,
                clip_duration_s=clip.duration_s,
                clip_fps=clip.fps,
                video_url=clip_video_url(clip.id) if clip.video_path else None,
                reviewer=reviewers.get(annotation.reviewed_by) if annotation.reviewed_by else None,
                annotator_flags=(flags or {}).get(name, []),
            )
        )
    return items, int(total)


def summary(*, session: Session, agreement_flags: FlagSource) -> ReviewSummary:
    """Sentences by status (every status, 0 included) and the flagged annotators."""
    counts = dict.fromkeys(sorted(REVIEW_STATUSES), 0)
    for status, n in session.execute(
        select(Annotation.status, func.count()).group_by(Annotation.status)
    ):
        counts[status] = int(n)
    flags = agreement_flags()
    pending = dict(
        session.execute(
            select(User.name, func.count())
            .join(Annotation, Annotation.annotator_id == User.id)
            .where(Annotation.status == "pending", User.name.in_(sorted(flags)))
            .group_by(User.name)
        ).all()
    )
    flagged = [
        FlaggedAnnotator(annotator=name, flags=flags[name], n_pending=int(pending.get(name, 0)))
        for name in sorted(flags)
    ]
    return ReviewSummary(counts=counts, flagged=flagged)


def _selected_ids(
    session: Session, body: BulkReviewCreate, agreement_flags: FlagSource
) -> list[int]:
    ids: Sequence[int] | None = body.annotation_ids
    if ids is None and body.annotator is None and body.flag is None:
        raise InvalidInput(
            "choose the sentences: give annotation_ids, an annotator or an agreement flag"
        )
    if ids is not None:
        if not ids:
            raise InvalidInput("annotation_ids is empty: give at least one id")
        if len(ids) > MAX_BULK_IDS:
            raise InvalidInput(f"give at most {MAX_BULK_IDS} annotation ids at once")
        wanted = sorted(set(ids))
        found = set(session.scalars(select(Annotation.id).where(Annotation.id.in_(wanted))))
        missing = [i for i in wanted if i not in found]
        if missing:
            raise InvalidInput(f"annotations {missing} do not exist; nothing was changed")
    if (
        body.annotator is not None
        and session.scalar(select(User.id).where(User.name == body.annotator)) is None
    ):
        raise NotFound(f"user {body.annotator!r} not found")
    filters = _filters(
        session,
        status=body.status,
        annotator=body.annotator,
        clip_id=None,
        flag=body.flag,
        agreement_flags=agreement_flags,
    )
    query = (
        select(Annotation.id).join(User, User.id == Annotation.annotator_id).where(*filters.where)
    )
    if ids is not None:
        query = query.where(Annotation.id.in_(sorted(set(ids))))
    return list(session.scalars(query.order_by(Annotation.id)))


def bulk_review(
    *, session: Session, reviewer: User, body: BulkReviewCreate, agreement_flags: FlagSource
) -> BulkReviewPublic:
    """Give one verdict to every annotation the selection picks, in one transaction."""
    text = _check_verdict(body.verdict, body.reason)
    ids = _selected_ids(session, body, agreement_flags)
    n_changed = 0
    for lo in range(0, len(ids), UPDATE_CHUNK):
        chunk = ids[lo : lo + UPDATE_CHUNK]
        n_changed += (
            session.scalar(
                select(func.count())
                .select_from(Annotation)
                .where(Annotation.id.in_(chunk), Annotation.status != body.verdict)
            )
            or 0
        )
    _apply_verdict(session, ids, reviewer=reviewer, verdict=body.verdict, reason=text)
    session.commit()
    log.info("%d annotations %s in bulk by %s", len(ids), body.verdict, reviewer.name)
    return BulkReviewPublic(
        verdict=body.verdict, n_matched=len(ids), n_changed=int(n_changed), annotation_ids=ids
    )
