"""Describing clips, parsed motions and features with a trained model (the CLI's describe, and
the service's through `app.training.serving`): a segment, or the timeline of a long clip.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Callable, Container
from pathlib import Path

import numpy as np

from app.clips.motion_input import motion_input
from app.errors import InvalidInput
from app.learning.describer import Description
from app.learning.text import tokenize
from app.learning.timeline import TimelineEntry, describe_timeline
from app.motion.bvh import Motion
from app.motion.features import extract_features
from app.training.dataset import (
    clip_features,
    segment_features,
)
from app.training.trained_model import TrainedModel

log = logging.getLogger(__name__)


def describe_clip(
    model: TrainedModel,
    clip_path: str | os.PathLike[str],
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    k: int = 5,
    subject: str | None = None,
) -> Description:
    """Describe one BVH clip (or the segment [start_s, end_s] of it)."""
    _check_describe_request(start_s, end_s, k, subject)
    features = clip_features(Path(clip_path), model.features)
    return describe_features(model, features, start_s=start_s, end_s=end_s, k=k, subject=subject)


def motion_features(model: TrainedModel, motion: Motion) -> np.ndarray:
    """A parsed motion's features as ``model`` expects them; a rig it cannot map is refused."""
    with motion_input():
        return extract_features(motion, model.features)


def describe_motion(
    model: TrainedModel,
    motion: Motion,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    k: int = 5,
    subject: str | None = None,
) -> Description:
    """Describe a parsed motion (e.g. an upload held in memory) or its [start_s, end_s]."""
    _check_describe_request(start_s, end_s, k, subject)
    features = motion_features(model, motion)
    return describe_features(model, features, start_s=start_s, end_s=end_s, k=k, subject=subject)


def _check_describe_request(
    start_s: float | None, end_s: float | None, k: int, subject: str | None = None
) -> None:
    if k < 1 or k > 100:
        raise InvalidInput(f"k must be between 1 and 100 (got {k})")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise InvalidInput(f"end {end_s} s is not after start {start_s} s")
    if subject is not None and not (tokenize(subject) and len(subject) <= 64):
        raise InvalidInput(
            f"subject must be a few words such as 'she' or 'a person' (got {subject!r})"
        )


def _piece(
    model: TrainedModel, features: np.ndarray, start_s: float | None, end_s: float | None
) -> np.ndarray:
    piece = segment_features(features, model.features.fps, start_s, end_s)
    if piece is None or len(piece) < 2:
        duration = len(features) / model.features.fps
        raise InvalidInput(
            f"segment [{start_s}, {end_s}] s of a {duration:.2f} s clip holds too few frames to "
            "describe: too short or outside the clip"
        )
    return piece


def describe_features(
    model: TrainedModel,
    features: np.ndarray,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    k: int = 5,
    subject: str | None = None,
    visible: Container[tuple[str, ...]] | None = None,
) -> Description:
    """Describe a clip's features, shape (n_frames, n_dims) at ``model.features.fps``
    (``visible``: only sentences of these meanings, see ``Describer.describe``)."""
    _check_describe_request(start_s, end_s, k, subject)
    piece = _piece(model, features, start_s, end_s)
    return model.describer.describe(piece, k, subject=subject, visible=visible)


def timeline_features(
    model: TrainedModel,
    features: np.ndarray,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    k: int = 3,
    subject: str | None = None,
    visible: Container[tuple[str, ...]] | None = None,
    stop: Callable[[], bool] | None = None,
) -> list[TimelineEntry]:
    """The clip (or [start_s, end_s]) as motion primitives, each described (times in the clip);
    ``stop`` as in ``describe_timeline`` (raises its ``Stopped``)."""
    _check_describe_request(start_s, end_s, k, subject)
    piece = _piece(model, features, start_s, end_s)
    offset = start_s or 0.0
    return [
        dataclasses.replace(entry, start_s=entry.start_s + offset, end_s=entry.end_s + offset)
        for entry in describe_timeline(
            model.describer, piece, k=k, subject=subject, visible=visible, stop=stop
        )
    ]
