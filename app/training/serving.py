"""Serving the active model: describing an upload (sentences and a timeline out; stores nothing),
and scoring annotation tasks with it (:class:`TaskScorer`, the annotation's ``TaskModel``)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Hashable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.annotation.models import Annotation
from app.annotation.task_scoring import sentence_log_prob
from app.clips import service as clip_service
from app.errors import AppError, Conflict, InvalidInput
from app.learning.timeline import Stopped
from app.motion.bvh import NO_LIMITS, BVHLimits
from app.training import describing, trained_model
from app.training.dataset import clip_features, segment_features
from app.training.models import ModelVersion
from app.training.schemas import (
    DescribedSentence,
    DescribedSymbol,
    DescriptionPublic,
    TimelinePiece,
)
from app.training.versions import load_active_model

log = logging.getLogger(__name__)

MAX_K = 20


class DescribeStopped(AppError):
    """A describe given up part-way: past its time limit, or its client went away."""

    status_code = 503
    headers = {"Retry-After": "1"}


@dataclass(frozen=True)
class Deadline:
    """When a describe gives up: ``timeout_s`` from now, or as soon as ``cancelled`` is set
    (its client went away). Checked between the stages and inside the timeline."""

    timeout_s: float
    cancelled: threading.Event = field(default_factory=threading.Event)
    started: float = field(default_factory=time.monotonic)

    def passed(self) -> bool:
        return self.cancelled.is_set() or time.monotonic() - self.started > self.timeout_s

    def check(self) -> None:
        if not self.passed():
            return
        if self.cancelled.is_set():
            raise DescribeStopped("the client went away: the describe was stopped")
        raise DescribeStopped(
            f"describing took longer than {self.timeout_s:g} s "
            "(MOTIONSCRIBE_DESCRIBE_TIMEOUT_S): describe a shorter clip, a segment of it "
            "(start_s, end_s), or without the timeline"
        )


def _sentences(pairs: list[tuple[str, float]]) -> list[DescribedSentence]:
    return [DescribedSentence(text=t, probability=round(float(p), 4)) for t, p in pairs]


def describe_upload(
    *,
    session: Session,
    models_dir: Path,
    filename: str,
    data: bytes,
    start_s: float | None = None,
    end_s: float | None = None,
    k: int = 5,
    limits: BVHLimits = NO_LIMITS,
    subject: str | None = None,
    timeline: bool = False,
    min_authors: int | None = None,
    deadline: Deadline | None = None,
) -> DescriptionPublic:
    """Describe an uploaded BVH (or joint-position array) with the active model, in the API's
    shape (the route adds a preview when asked). Stores nothing.

    With ``timeline`` the clip (or [start_s, end_s]) is also split into motion primitives, each
    described. With ``min_authors`` (for annotators, who may not see each other's sentences)
    only meanings that many different annotators wrote, none rejected since, and nothing the
    search made up. Conflict when no model is trained yet; InvalidInput with the reader's
    message for a bad file, a segment outside the clip or an unusable subject; DescribeStopped
    once ``deadline`` has passed.
    """
    check = deadline.check if deadline is not None else (lambda: None)
    if not 1 <= k <= MAX_K:
        raise InvalidInput(f"k must be between 1 and {MAX_K} (got {k})")
    # The file first: a refused file costs a parse held to ``limits``, nothing more.
    motion = clip_service.parse_upload(filename, data, limits)
    check()
    loaded = load_active_model(session=session, models_dir=models_dir)
    if loaded is None:
        raise Conflict(
            "no model is trained yet: a researcher starts one with POST /api/v1/training-runs "
            "once segments have linked sentences"
        )
    version, model = loaded
    visible = None
    if min_authors is not None:
        visible = annotator_meanings(
            session=session, version=version, model=model, min_authors=min_authors
        )
    check()
    features = describing.motion_features(model, motion)
    check()
    description = describing.describe_features(
        model, features, start_s=start_s, end_s=end_s, k=k, subject=subject, visible=visible
    )
    pieces = None
    if timeline:
        check()
        try:
            pieces = [
                TimelinePiece(
                    start_s=round(e.start_s, 3),
                    end_s=round(e.end_s, 3),
                    sentences=_sentences(e.description.sentences),
                    not_sure=e.description.not_sure,
                )
                for e in describing.timeline_features(
                    model,
                    features,
                    start_s=start_s,
                    end_s=end_s,
                    k=min(k, 3),
                    subject=subject,
                    visible=visible,
                    stop=deadline.passed if deadline is not None else None,
                )
            ]
        except Stopped:
            check()  # raises DescribeStopped: the deadline is what stopped the timeline
            raise
    return DescriptionPublic(
        model_version=version.id,
        sentences=_sentences(description.sentences),
        symbols=[
            DescribedSymbol(
                id=symbol,
                segment_ids=list(version.symbol_segments.get(str(symbol), [])),
                log_likelihood=float(log_likelihood),
                weight=float(weight),
            )
            for (symbol, log_likelihood), weight in zip(
                description.symbols, description.weights, strict=True
            )
        ],
        not_sure=description.not_sure,
        timeline=pieces,
    )


# Per model version: (the rejected sentences' state, their meanings). A rejection changes the
# state (how many, the latest review), and the meanings are worked out again.
_REJECTED: dict[int, tuple[tuple[int, object], frozenset[tuple[str, ...]]]] = {}
_REJECTED_LOCK = threading.Lock()


def annotator_meanings(
    *,
    session: Session,
    version: ModelVersion,
    model: trained_model.TrainedModel,
    min_authors: int,
) -> frozenset[tuple[str, ...]]:
    """The meanings an annotator may be shown: written by ``min_authors`` different
    annotators (the crowd's agreement, never one annotator's words), none rejected since."""
    return trained_model.meanings_with_authors(model, min_authors) - rejected_meanings(
        session=session, version=version, model=model
    )


def rejected_meanings(
    *, session: Session, version: ModelVersion, model: trained_model.TrainedModel
) -> frozenset[tuple[str, ...]]:
    """The meanings of every rejected sentence, in the model's terms. Training leaves rejected
    sentences out, but one rejected after the model was trained is still in it."""
    rejected = Annotation.status == "rejected"
    state = session.execute(
        select(func.count(), func.max(Annotation.reviewed_at)).where(rejected)
    ).one()
    key = (int(state[0]), state[1])
    with _REJECTED_LOCK:
        cached = _REJECTED.get(version.id)
    if cached is not None and cached[0] == key:
        return cached[1]
    sentences = session.scalars(select(Annotation.sentence).where(rejected))
    meanings = frozenset(model.describer.meaning(sentence) for sentence in sentences)
    with _REJECTED_LOCK:
        _REJECTED.clear()  # only the active version is asked for
        _REJECTED[version.id] = (key, meanings)
    return meanings


@dataclass
class TaskScorer:
    """The active model as the annotation task choice asks for it (its ``TaskModel``).

    Made per request: it keeps the features of the clips it has read, so several segments of a
    clip are extracted once.
    """

    version: Hashable
    model: trained_model.TrainedModel
    media_dir: Path
    _features: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def sentence_log_prob(self, sentence: str) -> tuple[float, int]:
        describer = self.model.describer
        return sentence_log_prob(describer.ngram, describer.vocabulary, sentence)

    def best_sentence(self, bvh_path: str, fps: float, span: tuple[int, int] | None) -> str:
        if bvh_path not in self._features:
            self._features[bvh_path] = clip_features(self.media_dir / bvh_path, self.model.features)
        features = self._features[bvh_path]
        start_s, end_s = (None, None) if span is None else (span[0] / fps, span[1] / fps)
        piece = segment_features(features, self.model.features.fps, start_s, end_s)
        if piece is None or len(piece) < 2:
            return ""
        description = self.model.describer.describe(piece, k=1)
        return description.sentences[0][0] if description.sentences else ""


def task_model(*, session: Session, models_dir: Path, media_dir: Path) -> TaskScorer | None:
    """The active model version as a TaskScorer, or None before the first one (or when its file
    is missing or changed: tasks are then chosen as if untrained, with a warning)."""
    try:
        loaded = load_active_model(session=session, models_dir=models_dir)
    except AppError as e:
        log.warning("task selection without the model: %s", e)
        return None
    if loaded is None:
        return None
    version, trained = loaded
    # The digest too: ids restart when a database is recreated, a model file's digest does not.
    return TaskScorer(version=(version.id, version.sha256), model=trained, media_dir=media_dir)
