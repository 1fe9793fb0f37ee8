"""Gold clips and annotator quality: admins vouch for clips, annotators are measured on them."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel, Field, StrictBool

from app.annotation import gold as gold_service
from app.auth import AdminUser, AnnotatorUser, ResearcherUser
from app.bounds import DbInt
from app.deps import SessionDep
from app.routing import GuardedRoute

router = APIRouter(route_class=GuardedRoute)


class GoldCreate(BaseModel):
    gold: StrictBool = Field(description="true: the clip's approved sentences are references")


class GoldClipPublic(BaseModel):
    clip_id: int
    name: str
    n_references: int = Field(description="Its approved sentences")


class GoldFeedbackPublic(BaseModel):
    agreement: float = Field(description="Content-word overlap with the closest reference, 0..1")
    closest: str
    n_references: int


class AnnotatorQualityPublic(BaseModel):
    annotator: str
    n_sentences: int
    n_gold: int = Field(description="Their sentences on gold clips with references")
    gold_agreement: float | None
    median_task_s: float | None = Field(
        description="Median time between their newest 200 sentences (breaks over 10 min left out)"
    )
    skip_rate: float | None


@router.put("/clips/{clip_id}/gold", response_model=GoldClipPublic)
def set_gold(
    clip_id: DbInt, body: GoldCreate, session: SessionDep, _admin: AdminUser
) -> GoldClipPublic:
    """Mark a clip gold, or not (409 while it has no approved sentence to compare with)."""
    clip = gold_service.set_gold(session=session, clip_id=clip_id, gold=body.gold)
    n = next((n for c, n in gold_service.gold_clips(session=session) if c.id == clip.id), 0)
    return GoldClipPublic(clip_id=clip.id, name=clip.name, n_references=n)


@router.get("/gold-clips", response_model=list[GoldClipPublic])
def read_gold_clips(session: SessionDep, _user: ResearcherUser) -> list[GoldClipPublic]:
    """The gold clips, with how many approved sentences each has."""
    return [
        GoldClipPublic(clip_id=c.id, name=c.name, n_references=n)
        for c, n in gold_service.gold_clips(session=session)
    ]


@router.get("/annotations/{annotation_id}/gold-feedback", response_model=GoldFeedbackPublic)
def read_gold_feedback(
    annotation_id: DbInt, session: SessionDep, user: AnnotatorUser
) -> GoldFeedbackPublic:
    """How a sentence on a gold clip compares with the clip's reference sentences (its author
    and researchers; 404 when it is not on a gold clip with references)."""
    got = gold_service.feedback(session=session, annotation_id=annotation_id, user=user)
    return GoldFeedbackPublic(
        agreement=got.agreement, closest=got.closest, n_references=got.n_references
    )


@router.get("/stats/annotators", response_model=list[AnnotatorQualityPublic])
def read_annotator_quality(
    session: SessionDep, _user: ResearcherUser
) -> list[AnnotatorQualityPublic]:
    """Each annotator's agreement on gold clips, time per task and skip rate."""
    return [
        AnnotatorQualityPublic(**vars(q)) for q in gold_service.annotator_quality(session=session)
    ]
