"""Annotators' sentences and researchers' motion segments, linked many-to-many."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, Column, ColumnElement, ForeignKey, Index, String, Table, text
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.clips.models import Clip
from app.db import Base, utcnow

segment_annotations = Table(
    "segment_annotations",
    Base.metadata,
    Column("segment_id", ForeignKey("segments.id", ondelete="CASCADE"), primary_key=True),
    Column("annotation_id", ForeignKey("annotations.id", ondelete="CASCADE"), primary_key=True),
)


class Annotation(Base):
    __tablename__ = "annotations"
    __table_args__ = (
        # An annotator's own clips (counts, latest time) without touching other rows.
        Index("ix_annotations_annotator_clip", "annotator_id", "clip_id"),
        # The few rejected sentences, for counts that leave them out (the stats page).
        Index(
            "ix_annotations_rejected",
            "id",
            postgresql_where=text("status = 'rejected'"),
            sqlite_where=text("status = 'rejected'"),
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"), index=True)
    annotator_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    time_s: Mapped[float]
    subject: Mapped[str] = mapped_column(String(64))
    sentence: Mapped[str] = mapped_column(String(1000))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    # Review: pending until a researcher approves or rejects it; rejected sentences (with the
    # reason shown to their author) stay out of training and exports; an edit makes it pending.
    status: Mapped[str] = mapped_column(
        String(16), default="pending", server_default="pending", index=True
    )
    review_reason: Mapped[str | None] = mapped_column(String(500), default=None)
    reviewed_by: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    reviewed_at: Mapped[datetime | None] = mapped_column(default=None)
    # Where the sentence came from (``app.annotation.drafts.PROVENANCES``): typed by its author,
    # or a model draft accepted or edited, and the model version whose draft the author saw
    # (None: no draft was shown). Training does not count an accepted draft as a new sentence.
    provenance: Mapped[str] = mapped_column(String(16), default="typed", server_default="typed")
    draft_model: Mapped[int | None] = mapped_column(default=None)
    # Brought in from another tool's file (``app.interchange``): "<format>:<file name>";
    # None for a sentence written here.
    source: Mapped[str | None] = mapped_column(String(200), default=None)

    segments: Mapped[list[Segment]] = relationship(
        secondary=segment_annotations, back_populates="annotations"
    )


class Segment(Base):
    """A motion segment, stored as exact frame indices of the clip's own frame rate."""

    __tablename__ = "segments"

    id: Mapped[int] = mapped_column(primary_key=True)
    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"), index=True)
    start_frame: Mapped[int]
    end_frame: Mapped[int]  # exclusive
    author_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    # Marked by hand (``drawn``), or the model's proposed segment accepted as it was or with
    # its bounds adjusted (``app.annotation.drafts.SEGMENT_PROVENANCES``), and by which model.
    provenance: Mapped[str] = mapped_column(String(16), default="drawn", server_default="drawn")
    draft_model: Mapped[int | None] = mapped_column(default=None)
    source: Mapped[str | None] = mapped_column(String(200), default=None)  # as Annotation's

    annotations: Mapped[list[Annotation]] = relationship(
        secondary=segment_annotations, back_populates="segments", order_by=Annotation.id
    )


class SegmentDraftRejection(Base):
    """A researcher turned down one of a model version's proposed segments of a clip: it is not
    proposed again (a newer model's proposals are its own)."""

    __tablename__ = "segment_draft_rejections"

    id: Mapped[int] = mapped_column(primary_key=True)
    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"), index=True)
    model_version: Mapped[int]
    start_frame: Mapped[int]
    end_frame: Mapped[int]
    rejected_by: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


# What happened to a sentence, in its history: a verdict (approved, rejected), a verdict taken
# back (pending again), or its text, time or subject changed (by its author: a fix of a
# rejected sentence, or an edit; by an admin).
ANNOTATION_EVENTS = frozenset({"approved", "rejected", "verdict-undone", "edited", "fixed"})


class AnnotationEvent(Base):
    """One entry of a sentence's review history: who did what when, the status before and
    after, the reason given, and for a change of text the old and new sentence."""

    __tablename__ = "annotation_events"

    id: Mapped[int] = mapped_column(primary_key=True)
    annotation_id: Mapped[int] = mapped_column(
        ForeignKey("annotations.id", ondelete="CASCADE"), index=True
    )
    kind: Mapped[str] = mapped_column(String(16))
    actor_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    old_status: Mapped[str | None] = mapped_column(String(16), default=None)
    new_status: Mapped[str | None] = mapped_column(String(16), default=None)
    reason: Mapped[str | None] = mapped_column(String(500), default=None)
    old_sentence: Mapped[str | None] = mapped_column(String(1000), default=None)
    new_sentence: Mapped[str | None] = mapped_column(String(1000), default=None)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class TaskSkip(Base):
    """An annotator passing on a clip's task; that clip waits until the annotator's others are done.

    ``reason`` is one of ``SKIP_REASONS`` or None; several annotators skipping a clip as a broken
    video flag it for researchers.
    """

    __tablename__ = "task_skips"
    __table_args__ = (Index("ix_task_skips_annotator_clip", "annotator_id", "clip_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    annotator_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"), index=True)
    time_s: Mapped[float]
    reason: Mapped[str | None] = mapped_column(String(32), default=None)
    comment: Mapped[str | None] = mapped_column(String(1000), default=None)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


BROKEN_VIDEO = "broken_video"  # the skip reason that reports a clip's video broken
SKIP_REASONS = frozenset({"unclear", BROKEN_VIDEO, "other"})


def is_open_broken_report() -> ColumnElement[bool]:
    """A skip (``TaskSkip``, with its ``Clip`` in the query) that reports the video broken since
    an admin last cleared the clip's reports."""
    return (TaskSkip.reason == BROKEN_VIDEO) & (
        Clip.reports_cleared_at.is_(None) | (TaskSkip.created_at > Clip.reports_cleared_at)
    )


REVIEW_STATUSES = frozenset({"pending", "approved", "rejected"})
REVIEW_VERDICTS = frozenset({"approved", "rejected"})
# What training and the exports read by default: everything but the rejected sentences.
USABLE_STATUSES = frozenset({"pending", "approved"})


def is_usable() -> ColumnElement[bool]:
    """The one rule for a sentence training and tasks count, as a query condition."""
    return Annotation.status.in_(sorted(USABLE_STATUSES))


class Guidance(Base):
    """The annotators' instructions with good and bad examples, edited by admins (one row)."""

    __tablename__ = "guidance"

    id: Mapped[int] = mapped_column(primary_key=True)
    instructions: Mapped[str] = mapped_column(String(5000))
    # [{"sentence": "...", "why": "..."}, ...]
    good_examples: Mapped[list[dict[str, str]]] = mapped_column(JSON, default=list)
    bad_examples: Mapped[list[dict[str, str]]] = mapped_column(JSON, default=list)
    updated_by: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class TaskSettings(Base):
    """How ``/tasks/next`` picks a clip, as an admin set it on the Admin page (one row; none:
    the server's ``task_strategy`` and ``task_coverage_floor`` settings)."""

    __tablename__ = "task_settings"

    id: Mapped[int] = mapped_column(primary_key=True)
    strategy: Mapped[str] = mapped_column(String(32))
    coverage_floor: Mapped[int]
    # When the annotate page offers the model's draft (``app.annotation.drafts.DRAFT_MODES``).
    draft_mode: Mapped[str] = mapped_column(String(16), default="off", server_default="off")
    updated_by: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
