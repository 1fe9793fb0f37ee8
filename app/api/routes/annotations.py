"""Annotations: sentences written at a playback time of a clip, and the sentence check."""

from __future__ import annotations

from typing import Annotated

import anyio
from fastapi import APIRouter, Depends, Query, Request, Response

from app import ratelimit
from app.annotation import review as review_service
from app.annotation import service as annotation_service
from app.annotation.schemas import (
    AnnotationCreate,
    AnnotationEventPublic,
    AnnotationListItem,
    AnnotationPublic,
    AnnotationUpdate,
    BulkReviewCreate,
    BulkReviewPublic,
    ReviewCreate,
    ReviewSummary,
    SentenceCheckPublic,
    SentenceCheckRequest,
)
from app.auth import AnnotatorUser, ResearcherUser, gate_user
from app.bounds import MAX_DB_INT, DbInt, Text
from app.config import Settings
from app.db_driver import DriverConnection, driver_connection
from app.deps import SessionDep, SettingsDep
from app.routing import GuardedRoute, database_threads
from app.stats import service as stats_service
from app.users.models import User

router = APIRouter(route_class=GuardedRoute)


@router.post("/sentences/check", response_model=SentenceCheckPublic)
def check_sentence(
    body: SentenceCheckRequest, settings: SettingsDep, user: AnnotatorUser
) -> SentenceCheckPublic:
    """Check a sentence against the quality rules without storing it."""
    return annotation_service.check(
        sentence=body.sentence,
        max_chars=settings.sentence_max_chars,
        min_words=settings.sentence_min_words,
    )


@router.post("/clips/{clip_id}/annotations", response_model=AnnotationPublic, status_code=201)
async def create_annotation(
    clip_id: DbInt,
    body: AnnotationCreate,
    request: Request,
    settings: SettingsDep,
    user: Annotated[User, Depends(gate_user("annotator"))],
) -> Response:
    """Store a sentence for a clip at a playback time (quality-checked, rate limited)."""
    # The busiest route. Who is asking was settled before the body was read (the gate,
    # app/routing.py); the rest of its database work (the rate limit, the clip, the insert) is
    # one threadpool call on one driver connection, so a request never holds a connection
    # while it waits for a thread, nor a thread while it waits for a connection. Few threads:
    # the work is short and holds the GIL, and forty threads taking turns at it (the default
    # pool) only add switching and tail latency.
    created = await anyio.to_thread.run_sync(
        _create_annotation, request, clip_id, body, settings, user,
        limiter=database_threads(request),
    )  # fmt: skip
    # Built from validated values just now: sent as it is, not validated again on the way out.
    return Response(created.model_dump_json(), status_code=201, media_type="application/json")


def _create_annotation(
    request: Request, clip_id: int, body: AnnotationCreate, settings: Settings, user: User
) -> AnnotationPublic:
    state = request.app.state
    with driver_connection(state.engine) as connection:

        def count(connection: DriverConnection) -> None:
            # In the insert's transaction when the limits live in this database.
            ratelimit.limit_annotations(
                state.rate_limiter,
                user_id=user.id,
                role=user.role,
                per_minute=settings.annotations_per_minute,
                connection=connection,
            )

        return annotation_service.create_annotation(
            connection=connection,
            clip_id=clip_id,
            annotator=user,
            annotation_in=body,
            max_chars=settings.sentence_max_chars,
            min_words=settings.sentence_min_words,
            count=count,
        )


@router.get("/clips/{clip_id}/annotations", response_model=list[AnnotationPublic])
def read_annotations(
    clip_id: DbInt,
    session: SessionDep,
    user: AnnotatorUser,
    annotator: Annotated[Text | None, Query(description="Only this user's (by name)")] = None,
    offset: Annotated[int, Query(ge=0, le=MAX_DB_INT)] = 0,
    limit: Annotated[int, Query(ge=1, le=annotation_service.MAX_LIST_LIMIT)] = 100,
) -> list[AnnotationPublic]:
    """A clip's annotations: annotators get their own, researchers and admins everyone's."""
    return annotation_service.list_clip_annotations(
        session=session,
        clip_id=clip_id,
        user=user,
        annotator=annotator,
        offset=offset,
        limit=limit,
    )


@router.get("/annotations/{annotation_id:int}", response_model=AnnotationPublic)
def read_annotation(
    annotation_id: DbInt, session: SessionDep, user: AnnotatorUser
) -> AnnotationPublic:
    """One annotation (annotators: only their own)."""
    return annotation_service.get_annotation(
        session=session, annotation_id=annotation_id, user=user
    )


@router.patch("/annotations/{annotation_id:int}", response_model=AnnotationPublic)
def update_annotation(
    annotation_id: DbInt,
    body: AnnotationUpdate,
    session: SessionDep,
    settings: SettingsDep,
    user: AnnotatorUser,
) -> AnnotationPublic:
    """Change one's own annotation (admins: anyone's); a new sentence is checked again."""
    return annotation_service.update_annotation(
        session=session,
        annotation_id=annotation_id,
        user=user,
        annotation_in=body,
        max_chars=settings.sentence_max_chars,
        min_words=settings.sentence_min_words,
    )


@router.delete("/annotations/{annotation_id:int}", status_code=204)
def delete_annotation(annotation_id: DbInt, session: SessionDep, user: AnnotatorUser) -> Response:
    """Delete one's own annotation (admins: anyone's)."""
    annotation_service.delete_annotation(session=session, annotation_id=annotation_id, user=user)
    return Response(status_code=204)


@router.get("/annotations", response_model=list[AnnotationListItem])
def read_all_annotations(
    session: SessionDep,
    user: AnnotatorUser,
    response: Response,
    status: Annotated[
        str | None,
        Query(
            description="pending, approved or rejected",
            json_schema_extra={"enum": ["approved", "pending", "rejected"]},
        ),
    ] = None,
    annotator: Annotated[Text | None, Query(description="Only this user's (by name)")] = None,
    clip_id: Annotated[int | None, Query(ge=1, le=MAX_DB_INT)] = None,
    flag: Annotated[
        str | None,
        Query(
            description="Only annotators with this agreement flag (researchers)",
            json_schema_extra={"enum": ["far timestamps", "low agreement"]},
        ),
    ] = None,
    offset: Annotated[int, Query(ge=0, le=MAX_DB_INT)] = 0,
    limit: Annotated[int, Query(ge=1, le=annotation_service.MAX_LIST_LIMIT)] = 100,
) -> list[AnnotationListItem]:
    """Annotations across clips, oldest first (annotators: their own); X-Total-Count header."""
    items, total = review_service.list_for_review(
        session=session,
        user=user,
        status=status,
        annotator=annotator,
        clip_id=clip_id,
        flag=flag,
        offset=offset,
        limit=limit,
        agreement_flags=lambda: stats_service.annotator_flags(session=session),
    )
    response.headers["X-Total-Count"] = str(total)
    return items


@router.post("/annotations/{annotation_id}/review", response_model=AnnotationPublic)
def review_annotation(
    annotation_id: DbInt, body: ReviewCreate, session: SessionDep, user: ResearcherUser
) -> AnnotationPublic:
    """Approve or reject a sentence (a rejection needs a reason, which its author sees)."""
    return review_service.review_annotation(
        session=session,
        annotation_id=annotation_id,
        reviewer=user,
        verdict=body.verdict,
        reason=body.reason,
    )


@router.delete("/annotations/{annotation_id}/review", response_model=AnnotationPublic)
def undo_review(
    annotation_id: DbInt, session: SessionDep, user: ResearcherUser
) -> AnnotationPublic:
    """Take a sentence's verdict back: pending again (409 if it has none); the history keeps
    both."""
    return review_service.undo_verdict(session=session, annotation_id=annotation_id, reviewer=user)


@router.get("/annotations/{annotation_id}/history", response_model=list[AnnotationEventPublic])
def read_review_history(
    annotation_id: DbInt, session: SessionDep, user: AnnotatorUser
) -> list[AnnotationEventPublic]:
    """Every verdict, undone verdict, edit and fix of a sentence, oldest first (with who, when,
    the reason and the old and new text); its author and researchers may read it."""
    return review_service.review_history(session=session, annotation_id=annotation_id, user=user)


@router.post("/annotations/bulk-review", response_model=BulkReviewPublic)
def bulk_review_annotations(
    body: BulkReviewCreate, session: SessionDep, user: ResearcherUser
) -> BulkReviewPublic:
    """One verdict for many sentences: by ids, by annotator and/or by agreement flag."""
    return review_service.bulk_review(
        session=session,
        reviewer=user,
        body=body,
        agreement_flags=lambda: stats_service.annotator_flags(session=session),
    )


@router.get("/review/summary", response_model=ReviewSummary)
def read_review_summary(session: SessionDep, user: ResearcherUser) -> ReviewSummary:
    """How many sentences are pending, approved and rejected, and the flagged annotators."""
    return review_service.summary(
        session=session, agreement_flags=lambda: stats_service.annotator_flags(session=session)
    )
