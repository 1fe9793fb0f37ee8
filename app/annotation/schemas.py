"""Request and response bodies of annotations, segments, tasks and the sentence check.

Only the types are checked here; every value rule (time within the clip, sentence quality, frame
bounds) lives in the services, so each rejection is one ``{"detail": "..."}`` message that says
what to fix.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator
from pydantic.config import JsonDict, JsonValue

from app.annotation.drafts import DraftMode, Provenance, SegmentProvenance
from app.bounds import NON_BLANK_PATTERN, TEXT_PATTERN, BodyInt, BodySmallCount, Seconds, Text


def _stated(**rules: str | int) -> Any:
    """Rules for the schema alone (the service checks them, in its own words)."""
    stated: JsonDict = dict(rules)
    return Field(json_schema_extra=stated)


class _Timestamped(BaseModel):
    created_at: datetime
    updated_at: datetime

    @field_validator("created_at", "updated_at")
    @classmethod
    def _utc(cls, value: datetime) -> datetime:
        # SQLite hands timestamps back without their zone; every timestamp we write is UTC.
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value


class SentenceCheckRequest(BaseModel):
    sentence: Text


class SentenceCheckPublic(BaseModel):
    ok: bool
    sentence: str = Field(description="The sentence as it would be stored (whitespace normalised)")
    problems: list[str] = Field(description="What to fix, one message per failed rule")


class DraftShown(BaseModel):
    """The model draft the annotator saw while writing (``GET /clips/{id}/draft``)."""

    sentence: Text = Field(description="The draft as it was shown")
    model_version: BodyInt = Field(description="The model version that drafted it")
    started_from_draft: bool = Field(
        default=False, description="The sentence box was filled from the draft (accept, edit)"
    )
    own_sentence: Text | None = Field(
        default=None,
        description="What the annotator had written before the draft appeared (after-typing)",
    )


class AnnotationCreate(BaseModel):
    time_s: Seconds = Field(description="Playback time in seconds, within [0, clip duration]")
    subject: Annotated[Text, _stated(pattern=NON_BLANK_PATTERN, maxLength=64)] = Field(
        description="The sentence's subject, e.g. 'a person' (free text)"
    )
    sentence: Text
    draft: DraftShown | None = Field(
        default=None,
        description="The model draft seen while writing, if any: it decides the provenance",
    )


class AnnotationUpdate(BaseModel):
    """Fields left out (or null) keep their value; a new sentence is checked again."""

    time_s: Seconds | None = None
    subject: Text | None = None
    sentence: Text | None = None


class AnnotationPublic(_Timestamped):
    id: int
    clip_id: int
    annotator_id: int
    annotator: str = Field(description="The annotator's user name")
    time_s: float
    subject: str
    sentence: str = Field(description="Stored as typed (whitespace normalised); render escaped")
    status: str = Field(
        default="pending", description="Review: 'pending', 'approved' or 'rejected'"
    )
    review_reason: str | None = Field(
        default=None, description="Why it was rejected (or the reviewer's note on approval)"
    )
    reviewed_at: datetime | None = None
    provenance: Provenance = Field(
        default="typed",
        description="typed: the author's own words; draft-accepted: the model's draft as shown; "
        "draft-edited: written with the draft in view",
    )
    draft_model: int | None = Field(
        default=None, description="The model version whose draft the author saw"
    )

    @field_validator("reviewed_at")
    @classmethod
    def _utc_reviewed(cls, value: datetime | None) -> datetime | None:
        return value.replace(tzinfo=UTC) if value is not None and value.tzinfo is None else value


class AnnotationEventPublic(BaseModel):
    """One entry of a sentence's review history, oldest first."""

    id: int
    kind: str = Field(description="approved, rejected, verdict-undone, edited or fixed")
    actor: str | None = Field(description="Who did it (None: the user was deleted)")
    old_status: str | None
    new_status: str | None
    reason: str | None = Field(description="The reviewer's reason, for a verdict")
    old_sentence: str | None = Field(description="For an edit or a fix: the text before")
    new_sentence: str | None = Field(description="For an edit or a fix: the text after")
    created_at: datetime

    @field_validator("created_at")
    @classmethod
    def _utc_created(cls, value: datetime) -> datetime:
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value


class AnnotationListItem(AnnotationPublic):
    """An annotation with what the review queue shows beside it."""

    clip_name: str
    clip_duration_s: float
    clip_fps: float
    video_url: str | None = Field(description="The clip's rendered video, once ready")
    reviewer: str | None = Field(description="Who reviewed it last, if anyone")
    annotator_flags: list[str] = Field(
        description="The author's agreement flags ('low agreement', 'far timestamps')"
    )


# A rejection needs a reason (its author sees it): stated for clients and fuzzers, checked by
# the review service (which says so in its own words).
_REASON_WHEN_REJECTING: JsonDict = {
    "if": {"properties": {"verdict": {"const": "rejected"}}, "required": ["verdict"]},
    "then": {
        "required": ["reason"],
        "properties": {"reason": {"type": "string", "pattern": "\\S", "maxLength": 500}},
    },
}


class ReviewCreate(BaseModel):
    model_config = ConfigDict(json_schema_extra=_REASON_WHEN_REJECTING)

    verdict: str = Field(
        description="'approved' or 'rejected'", json_schema_extra={"enum": ["approved", "rejected"]}
    )
    reason: Text | None = Field(
        default=None, description="Required when rejecting: shown to the annotator (<= 500)"
    )


_CHOSEN_RULES: list[tuple[str, JsonDict]] = [
    ("annotation_ids", {"type": "array", "minItems": 1}),
    ("annotator", {"type": "string", "pattern": TEXT_PATTERN}),
    ("flag", {"type": "string", "enum": ["far timestamps", "low agreement"]}),
]
# The service's "give annotation_ids, an annotator or an agreement flag".
_CHOSEN_BY: list[JsonValue] = [
    {"required": [key], "properties": {key: rule}} for key, rule in _CHOSEN_RULES
]


class BulkReviewCreate(BaseModel):
    """Annotations chosen by ids, by annotator and/or by an agreement flag (all given must
    match), among those whose current status is ``status`` (null: any status)."""

    model_config = ConfigDict(json_schema_extra={**_REASON_WHEN_REJECTING, "anyOf": _CHOSEN_BY})

    verdict: str = Field(
        description="'approved' or 'rejected'", json_schema_extra={"enum": ["approved", "rejected"]}
    )
    reason: Text | None = None
    annotation_ids: list[BodyInt] | None = Field(
        default=None, description="At most 1000 ids", json_schema_extra={"minItems": 1}
    )
    annotator: Text | None = Field(default=None, description="Every sentence of this user (name)")
    flag: str | None = Field(
        default=None,
        description="Every sentence of the annotators with this agreement flag",
        json_schema_extra={"enum": ["far timestamps", "low agreement", None]},
    )
    status: str | None = Field(
        default="pending",
        description="Only those with this status now",
        json_schema_extra={"enum": ["approved", "pending", "rejected", None]},
    )


class FlaggedAnnotator(BaseModel):
    annotator: str
    flags: list[str]
    n_pending: int = Field(description="Their sentences still pending review")


class ReviewSummary(BaseModel):
    counts: dict[str, int] = Field(description="Sentences by review status")
    flagged: list[FlaggedAnnotator] = Field(description="Annotators with agreement flags")


class BulkReviewPublic(BaseModel):
    verdict: str
    n_matched: int = Field(description="Annotations the selection picked")
    n_changed: int = Field(description="Of those, how many had another verdict before")
    annotation_ids: list[int]


class LinkedAnnotation(BaseModel):
    id: int
    sentence: str
    subject: str
    time_s: float
    annotator_id: int
    annotator: str


class ProposedBounds(BaseModel):
    """One of a model version's proposed segments (``GET /clips/{id}/segment-drafts``)."""

    model_version: BodyInt
    start_frame: BodyInt
    end_frame: BodyInt


class SegmentCreate(BaseModel):
    start_s: Seconds
    end_s: Seconds
    annotation_ids: list[BodyInt] = Field(default_factory=list)
    draft: ProposedBounds | None = Field(
        default=None,
        description="The proposed segment this one started from, if any: it decides the "
        "provenance (draft-accepted with its very bounds, else draft-adjusted)",
    )
    allow_overlap: bool = Field(
        default=False,
        description="Save it even where it overlaps another segment of the clip (409 otherwise)",
    )


class SegmentDraftPublic(BaseModel):
    model_version: int
    start_frame: int
    end_frame: int = Field(description="Exclusive")
    start_s: float
    end_s: float
    sentence: str | None = Field(description="The model's top sentence for the piece, if any")
    probability: float | None
    annotation_ids: list[int] = Field(
        description="The clip's sentences written inside the piece and not yet linked"
    )


class SegmentUpdate(BaseModel):
    """Bounds left out keep their value. ``annotation_ids`` replaces the links; ``add_`` and
    ``remove_annotation_ids`` change them (applied after a replacement)."""

    start_s: Seconds | None = None
    end_s: Seconds | None = None
    annotation_ids: list[BodyInt] | None = None
    add_annotation_ids: list[BodyInt] = Field(default_factory=list)
    remove_annotation_ids: list[BodyInt] = Field(default_factory=list)
    allow_overlap: bool = Field(
        default=False,
        description="Take the new bounds even where they overlap another segment (409 otherwise)",
    )


class SegmentPublic(_Timestamped):
    id: int
    clip_id: int
    fps: float
    start_frame: int = Field(description="First frame of the segment (clip's own frame rate)")
    end_frame: int = Field(description="One past the last frame (exclusive)")
    start_s: float = Field(description="start_frame / fps")
    end_s: float = Field(description="end_frame / fps")
    author_id: int | None
    annotations: list[LinkedAnnotation]
    warnings: list[str] = Field(description="Overlaps with other segments, stray annotations")
    provenance: SegmentProvenance = Field(
        default="drawn",
        description="drawn by hand, or a model's proposed segment accepted or adjusted",
    )
    draft_model: int | None = Field(default=None, description="The proposing model version")


class DraftPublic(BaseModel):
    sentence: str = Field(description="The model's top sentence for the motion at time_s")
    probability: float = Field(description="Calibrated P(the sentence describes the motion)")
    start_s: float = Field(description="Where the model's piece holding time_s starts")
    end_s: float
    model_version: int
    mode: Literal["after-typing", "always"]


class TaskClip(BaseModel):
    id: int
    name: str
    fps: float
    n_frames: int
    duration_s: float
    render_status: str
    video_url: str
    poster_url: str


class TaskPublic(BaseModel):
    clip_id: int
    time_s: float = Field(description="Where to start playback and what to describe")
    subject: str = Field(description="Subject word suggested for the sentence")
    segment_id: int | None = Field(
        default=None, description="The segment lacking sentences that time_s lies in, if any"
    )
    reason: str = Field(description="Why this clip was chosen (the score's terms)")
    score: float
    clip: TaskClip
    draft_mode: DraftMode = Field(
        default="off",
        description="When to offer the model's draft (GET /clips/{clip_id}/draft): off, "
        "after-typing or always",
    )
    gold: bool = Field(
        default=False,
        description="A qualification task on a gold clip: after saving, GET "
        "/annotations/{id}/gold-feedback says how the sentence compares",
    )


class TaskSkipCreate(BaseModel):
    clip_id: BodyInt
    time_s: Seconds = Field(description="The task's playback time")
    reason: str | None = Field(
        default=None,
        description="Why: 'unclear', 'broken_video' or 'other' (optional)",
        json_schema_extra={"enum": ["broken_video", "other", "unclear", None]},
    )
    comment: Text | None = Field(default=None, max_length=1000, description="Optional free text")


class TaskSkipPublic(BaseModel):
    id: int
    clip_id: int
    time_s: float
    reason: str | None
    comment: str | None
    created_at: datetime

    @field_validator("created_at")
    @classmethod
    def _utc(cls, value: datetime) -> datetime:
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value


class PairingCreate(BaseModel):
    actions: list[str] = Field(
        description="Applied in order: 'whole_clip', 'boundaries', 'link_inside'",
        json_schema_extra={
            "minItems": 1,
            "items": {"type": "string", "enum": ["whole_clip", "boundaries", "link_inside"]},
        },
    )


class BulkPairingCreate(PairingCreate):
    clip_ids: list[BodyInt] = Field(
        description="The clips (at most 500)", json_schema_extra={"minItems": 1}
    )


class PairingLink(BaseModel):
    segment_id: int
    annotation_id: int


class PairingResult(BaseModel):
    clip_id: int
    clip_name: str
    created_segment_ids: list[int] = Field(default_factory=list)
    links: list[PairingLink] = Field(
        default_factory=list, description="The (segment, sentence) links made"
    )
    notes: list[str] = Field(default_factory=list, description="What was skipped, and why")


# The guidance's limits. Stated here for the schema; app/annotation/guidance.py checks them,
# listing every problem at once for the Admin page's form.
GUIDANCE_MAX_EXAMPLES = 20
GUIDANCE_MAX_EXAMPLE_CHARS = 300
GUIDANCE_MAX_INSTRUCTIONS_CHARS = 5000


class GuidanceExample(BaseModel):
    sentence: Annotated[
        Text, _stated(pattern=NON_BLANK_PATTERN, maxLength=GUIDANCE_MAX_EXAMPLE_CHARS)
    ]
    why: Annotated[Text, _stated(maxLength=GUIDANCE_MAX_EXAMPLE_CHARS)] = ""


class GuidanceUpdate(BaseModel):
    instructions: Annotated[
        Text, _stated(pattern=NON_BLANK_PATTERN, maxLength=GUIDANCE_MAX_INSTRUCTIONS_CHARS)
    ] = Field(description="Plain text; blank lines separate paragraphs")
    good_examples: list[GuidanceExample] = Field(
        default_factory=list, json_schema_extra={"maxItems": GUIDANCE_MAX_EXAMPLES}
    )
    bad_examples: list[GuidanceExample] = Field(
        default_factory=list, json_schema_extra={"maxItems": GUIDANCE_MAX_EXAMPLES}
    )


class GuidancePublic(GuidanceUpdate):
    updated_at: datetime | None
    updated_by: str | None
    is_default: bool = Field(description="No admin has edited them yet")

    @field_validator("updated_at")
    @classmethod
    def _utc(cls, value: datetime | None) -> datetime | None:
        return value.replace(tzinfo=UTC) if value is not None and value.tzinfo is None else value


class TaskStrategyUpdate(BaseModel):
    strategy: Literal["least-annotated", "random", "uncertain"] = Field(
        description="least-annotated: the neediest clip (with a model, also the most perplexing "
        "and most disputed); random: any clip; uncertain: every clip first gets coverage_floor "
        "sentences, then the clip the active model is least sure of"
    )
    coverage_floor: BodySmallCount = Field(
        default=2, description="uncertain: sentences every clip gets before the model decides"
    )
    draft_mode: DraftMode | None = Field(
        default=None,
        description="When the annotate page offers the model's sentence as a draft: off "
        "(unbiased collection), after-typing (to compare with one's own) or always; "
        "left out: unchanged",
    )


class TaskStrategyPublic(TaskStrategyUpdate):
    draft_mode: DraftMode = Field(
        description="When the annotate page offers the model's sentence as a draft"
    )
    is_default: bool = Field(description="No admin has set it: the server's settings apply")
    updated_by: str | None
    updated_at: datetime | None
    n_clips: int = Field(description="Rendered clips")
    n_scored: int = Field(description="Rendered clips with an uncertainty under the active model")

    @field_validator("updated_at")
    @classmethod
    def _utc(cls, value: datetime | None) -> datetime | None:
        return value.replace(tzinfo=UTC) if value is not None and value.tzinfo is None else value
