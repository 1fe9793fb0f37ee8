"""A trained model as the training layer holds it (`TrainedModel`: the describer and the feature
settings its inputs need), training one from segments or from files, and its model file.

Here files meet the pure core: pairs.csv and BVH clips are read, features extracted, the
learner fitted, and the model written as one file. Core errors become ``InvalidInput`` here.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app import __version__
from app.errors import InvalidInput, ModelFileError
from app.learning.describer import Describer, WarmStart
from app.learning.describer_config import PRESETS, DescriberConfig
from app.motion.features import FeatureConfig, feature_layout
from app.training.dataset import (
    PairsSegment,
    load_segment_features,
    read_pairs,
)
from app.training.model_file import load_model, save_model

log = logging.getLogger(__name__)


DEFAULT_FEATURES = FeatureConfig()


@dataclass
class TrainedModel:
    """A describer with the feature settings its inputs must be extracted with."""

    describer: Describer
    features: FeatureConfig
    meta: dict[str, Any] = field(default_factory=dict)


def config_by_name(name: str, **overrides: Any) -> DescriberConfig:
    if name not in PRESETS:
        raise InvalidInput(f"unknown config {name!r}: choose one of {', '.join(sorted(PRESETS))}")
    return PRESETS[name].replace(**overrides)


def train_model(
    segments: Sequence[PairsSegment],
    features: Sequence[np.ndarray],
    config: DescriberConfig,
    feature_config: FeatureConfig,
    *,
    random_state: int = 0,
    n_jobs: int = 1,
    scheduler_address: str | None = None,
    progress: bool = False,
    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    on_progress: Callable[[str, float], None] | None = None,
    warm_start: WarmStart | None = None,
) -> TrainedModel:
    """Fit a describer; ``bank_reuse`` (see `bank_reuse_from`) skips HMMs fitted before, and
    ``warm_start`` (see `warm_start_from`) starts the others from an earlier model's."""
    started = time.perf_counter()
    try:
        describer = Describer(
            config,
            fps=feature_config.fps,
            random_state=random_state,
            n_jobs=n_jobs,
            scheduler_address=scheduler_address,
            progress=progress,
        ).fit(
            features,
            [s.sentences for s in segments],
            groups=[s.session or s.clip for s in segments],
            bank_reuse=bank_reuse,
            warm_start=warm_start,
            on_progress=on_progress,
        )
    except ValueError as e:
        raise InvalidInput(f"cannot train: {e}") from None
    meta = {
        "motionscribe_version": __version__,
        "trained_seconds": round(time.perf_counter() - started, 3),
        "n_segments": len(segments),
        "n_sentences": sum(len(s.sentences) for s in segments),
        "segments": [
            {"clip": s.clip, "start_s": s.start_s, "end_s": s.end_s, "label": s.label}
            for s in segments
        ],
        # What each symbol's HMM was fitted from, so a later training can reuse it.
        "symbol_fit_keys": list(describer.bank.fit_keys_),
        "n_symbols_reused": int(describer.bank.reused_.sum()),
        "n_symbols_warm_started": int(describer.bank.warm_started_.sum()),
        "meaning_authors": meaning_authors(describer, segments),
    }
    return TrainedModel(describer, feature_config, meta)


def meaning_authors(describer: Describer, segments: Sequence[PairsSegment]) -> dict[str, int]:
    """How many different annotators wrote each meaning (``Describer.meaning``, words joined
    by spaces); sentences whose writer the pairs do not name count for nobody."""
    authors: dict[str, set[str]] = {}
    for segment in segments:
        for sentence, annotator in zip(segment.sentences, segment.annotators, strict=False):
            if annotator:
                key = " ".join(describer.meaning(sentence))
                authors.setdefault(key, set()).add(annotator)
    return {key: len(names) for key, names in sorted(authors.items())}


def meanings_with_authors(model: TrainedModel, min_authors: int) -> frozenset[tuple[str, ...]]:
    """The meanings at least ``min_authors`` different annotators wrote (none for a model file
    from before authors were counted)."""
    counts = model.meta.get("meaning_authors")
    if not isinstance(counts, dict):
        return frozenset()
    return frozenset(tuple(key.split()) for key, n in counts.items() if int(n) >= min_authors)


def warm_start_from(
    model: TrainedModel, previous_keys: Sequence[Hashable], keys: Sequence[Hashable]
) -> WarmStart | None:
    """``model`` as the warm start of a training on segments ``keys`` (any identity: database
    ids, clip and times), ``previous_keys`` being the identities of the segments it was trained
    on, in its order. None when its features are laid out otherwise."""
    if feature_layout(model.features) != feature_layout(DEFAULT_FEATURES):
        return None
    symbol_of = {
        previous_keys[i]: symbol
        for symbol, members in enumerate(model.describer.symbol_segments)
        for i in members
        if i < len(previous_keys)
    }
    return model.describer.warm_start_from([symbol_of.get(key) for key in keys])


def bank_reuse_from(model: TrainedModel) -> dict[str, dict[str, np.ndarray]]:
    """A model's fitted HMMs by fit key (empty for model files from before fit keys)."""
    keys = model.meta.get("symbol_fit_keys") or []
    bank = model.describer.bank
    if len(keys) != bank.n_symbols_:
        return {}
    return {key: bank.symbol_parameters(k) for k, key in enumerate(keys)}


def train(
    *,
    clips_dir: str | os.PathLike[str],
    pairs_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config: DescriberConfig,
    feature_config: FeatureConfig = DEFAULT_FEATURES,
    random_state: int = 0,
    n_jobs: int = 1,
    scheduler_address: str | None = None,
    progress: bool = False,
    drafts: str = "exclude",
) -> TrainedModel:
    """Train on every segment of ``pairs_path`` and write the model file ``out`` (accepted
    model drafts count as ``drafts`` says: ``dataset.DRAFT_POLICIES``)."""
    segments = read_pairs(pairs_path, drafts=drafts)
    features = load_segment_features(segments, clips_dir, feature_config, progress=progress)
    model = train_model(
        segments,
        features,
        config,
        feature_config,
        random_state=random_state,
        n_jobs=n_jobs,
        scheduler_address=scheduler_address,
        progress=progress,
    )
    save_trained_model(out, model)
    return model


def save_trained_model(path: str | os.PathLike[str], model: TrainedModel) -> Path:
    arrays, meta = model.describer.to_arrays()
    features = dataclasses.asdict(model.features)
    if features.get("joint_map") is not None:
        features["joint_map"] = dict(features["joint_map"])
    layout = {"feature_layout": feature_layout(model.features)}
    return save_model(path, arrays, {**meta, **model.meta, "features": features, **layout})


def load_trained_model(path: str | os.PathLike[str]) -> TrainedModel:
    arrays, meta = load_model(path)
    try:
        features = FeatureConfig(**meta["features"])
    except (KeyError, TypeError, ValueError) as e:
        raise ModelFileError(f"{path}: model file is incomplete or inconsistent ({e!r})") from None
    if meta.get("feature_layout") != feature_layout(features):
        raise ModelFileError(
            f"{path}: the model was trained on motion features laid out differently from this "
            f"MotionScribe's (layout {meta.get('feature_layout')!r}, now "
            f"{feature_layout(features)!r}); train the model again"
        )
    try:
        describer = Describer.from_arrays(arrays, meta)
    except (KeyError, TypeError, ValueError) as e:
        raise ModelFileError(f"{path}: model file is incomplete or inconsistent ({e!r})") from None
    return TrainedModel(describer, features, meta)
