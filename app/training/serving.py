"""Describing with the active model: an upload in, sentences and a timeline out; stores nothing."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.orm import Session

from app.clips import service as clip_service
from app.errors import Conflict, InvalidInput
from app.motion.bvh import NO_LIMITS, BVHLimits
from app.training import pipeline
from app.training.versions import load_active_model

MAX_K = 20


@dataclass(frozen=True)
class DescribedSymbol:
    id: int
    segment_ids: list[int]
    log_likelihood: float
    weight: float


@dataclass(frozen=True)
class DescribedPiece:
    start_s: float
    end_s: float
    sentences: list[tuple[str, float]]  # (text, probability), best first
    not_sure: bool


@dataclass(frozen=True)
class DescribeResult:
    model_version: int
    sentences: list[tuple[str, float]]  # (text, probability it describes the motion), best first
    symbols: list[DescribedSymbol]  # most probable first
    not_sure: bool
    timeline: list[DescribedPiece] | None = None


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
) -> DescribeResult:
    """Describe an uploaded BVH with the active model. Stores nothing.

    With ``timeline`` the clip (or [start_s, end_s]) is also split into motion primitives, each
    described. Conflict when no model is trained yet; InvalidInput with the reader's message
    for a bad file, a segment outside the clip or an unusable subject.
    """
    if not 1 <= k <= MAX_K:
        raise InvalidInput(f"k must be between 1 and {MAX_K} (got {k})")
    # The file first: a refused file costs a parse held to ``limits``, nothing more.
    motion = clip_service.parse_upload(filename, data, limits)
    loaded = load_active_model(session=session, models_dir=models_dir)
    if loaded is None:
        raise Conflict(
            "no model is trained yet: a researcher starts one with POST /api/v1/training-runs "
            "once segments have linked sentences"
        )
    version, model = loaded
    features = pipeline.motion_features(model, motion)
    description = pipeline.describe_features(
        model, features, start_s=start_s, end_s=end_s, k=k, subject=subject
    )
    pieces = None
    if timeline:
        pieces = [
            DescribedPiece(
                start_s=round(e.start_s, 3),
                end_s=round(e.end_s, 3),
                sentences=[(t, float(p)) for t, p in e.description.sentences],
                not_sure=e.description.not_sure,
            )
            for e in pipeline.timeline_features(
                model, features, start_s=start_s, end_s=end_s, k=min(k, 3), subject=subject
            )
        ]
    return DescribeResult(
        model_version=version.id,
        sentences=[(text, float(p)) for text, p in description.sentences],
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
