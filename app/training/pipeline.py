"""Train, describe and evaluate: the flows behind the CLI (and, later, the worker and the API).

Here files meet the pure core: pairs.csv and BVH clips are read, features extracted, the
learner fitted, and the model written as one file. Core errors become ``InvalidInput`` here.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections import Counter
from collections.abc import Callable, Container, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app import __version__
from app.clips.reading import motion_input
from app.errors import InvalidInput, ModelFileError
from app.learning.describer import Describer, Description, WarmStart
from app.learning.describer_config import PRESETS, DescriberConfig
from app.learning.evaluation import (
    EvaluationReport,
    LabelIndex,
    evaluate_sentences,
    first_correct_rank,
)
from app.learning.phrasing import learn_subject_phrases, meaning_key, split_subject
from app.learning.retrieval import NearestNeighbourDescriber, RocketNeighbourDescriber
from app.learning.text import normalise_sentence, tokenize
from app.learning.timeline import TimelineEntry, describe_timeline
from app.motion.bvh import Motion
from app.motion.features import FeatureConfig, extract_features, feature_layout
from app.training.dataset import (
    PairsSegment,
    clip_features,
    load_segment_features,
    read_pairs,
    segment_features,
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


@dataclass
class EvaluationResult:
    config: str
    report: EvaluationReport
    n_train_segments: int
    n_symbols: int
    ceiling: float  # fraction of test segments with a reference sentence seen in training
    train_seconds: float
    describe_ms_p50: float
    examples: list[dict[str, Any]]
    # Per test segment (in test order): rank of its first correct sentence, None if none.
    ranks: list[int | None] = field(default_factory=list)
    # When a shown sentence counts as right for the calibration figures: "label" (label
    # accuracy's rule) or "crowd" (without labels: the clip's own crowd said its meaning).
    right_when: str = "label"

    def as_dict(self) -> dict[str, Any]:
        return {
            "config": self.config,
            **self.report.as_dict(),
            "n_train_segments": self.n_train_segments,
            "n_symbols": self.n_symbols,
            "exact_match_ceiling": self.ceiling,
            "train_seconds": self.train_seconds,
            "describe_ms_p50": self.describe_ms_p50,
            "right_when": self.right_when,
        }


def split_segments(
    segments: Sequence[PairsSegment],
    *,
    test_fraction: float | None,
    use_split_column: bool,
    seed: int,
) -> tuple[list[int], list[int]]:
    """Train and test indices. Random splits keep every clip's segments on one side."""
    if use_split_column:
        test = [i for i, s in enumerate(segments) if s.split == "test"]
    else:
        if test_fraction is None or not 0 < test_fraction < 1:
            raise InvalidInput(f"--test-fraction must be between 0 and 1 (got {test_fraction})")
        clips = sorted({s.clip for s in segments})
        rng = np.random.default_rng(seed)
        n_test = max(1, round(test_fraction * len(clips)))
        test_clips = set(rng.permutation(clips)[:n_test].tolist())
        test = [i for i, s in enumerate(segments) if s.clip in test_clips]
    train = sorted(set(range(len(segments))) - set(test))
    if not train or not test:
        raise InvalidInput(f"split leaves {len(train)} training and {len(test)} test segments")
    return train, test


def symbol_is_correct(
    model: TrainedModel, symbol: int, train_segments: Sequence[PairsSegment], test: PairsSegment
) -> bool:
    """Whether the recognised symbol stands for the test segment's motion.

    With a ``label`` column: the majority label of the symbol's training segments equals the
    test label. Without: the symbol's training sentences include one of the test references.
    """
    members = model.describer.symbol_segments[symbol]
    if test.label is not None:
        labels = Counter(train_segments[m].label for m in members)
        return labels.most_common(1)[0][0] == test.label
    references = {normalise_sentence(s) for s in test.sentences}
    said = {normalise_sentence(s) for m in members for s in train_segments[m].sentences}
    return bool(references & said)


def evaluate(
    *,
    clips_dir: str | os.PathLike[str],
    pairs_path: str | os.PathLike[str],
    configs: Sequence[DescriberConfig],
    feature_config: FeatureConfig = DEFAULT_FEATURES,
    test_fraction: float | None = 0.2,
    split_column: str | None = None,
    k: int = 5,
    seed: int = 0,
    n_jobs: int = 1,
    scheduler_address: str | None = None,
    progress: bool = False,
    with_retrieval: bool = True,
    drafts: str = "exclude",
) -> list[EvaluationResult]:
    """The paper's protocol: train on one part, describe the held-out segments, score top-k.

    The ``retrieval`` peer (nearest neighbours, `app.learning.retrieval`) is scored on the
    same split unless ``with_retrieval`` is False.
    """
    segments = read_pairs(pairs_path, split_column=split_column, drafts=drafts)
    features = load_segment_features(segments, clips_dir, feature_config, progress=progress)
    train_idx, test_idx = split_segments(
        segments, test_fraction=test_fraction, use_split_column=split_column is not None, seed=seed
    )
    return evaluate_split(
        segments,
        features,
        train_idx,
        test_idx,
        configs,
        feature_config,
        k=k,
        seed=seed,
        n_jobs=n_jobs,
        scheduler_address=scheduler_address,
        progress=progress,
        with_retrieval=with_retrieval,
    )


def evaluate_split(
    segments: Sequence[PairsSegment],
    features: Sequence[np.ndarray],
    train_idx: Sequence[int],
    test_idx: Sequence[int],
    configs: Sequence[DescriberConfig],
    feature_config: FeatureConfig = DEFAULT_FEATURES,
    *,
    k: int = 5,
    seed: int = 0,
    n_jobs: int = 1,
    scheduler_address: str | None = None,
    progress: bool = False,
    on_progress: Callable[[str, float], None] | None = None,
    with_retrieval: bool = False,
    on_model: Callable[[str, TrainedModel], None] | None = None,
    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    warm_start: WarmStart | None = None,
) -> list[EvaluationResult]:
    """Train each config on ``train_idx``, describe the ``test_idx`` segments, score top-k.

    ``features[i]`` has shape (n_frames_i, n_dims); ``on_progress`` as in `train_model`;
    ``on_model(config name, model)`` sees each trained model (to describe more with it).
    ``with_retrieval`` adds the peers' rows on the same split: ``retrieval`` (nearest
    neighbours on segment summaries) and ``retrieval-rocket`` (on MiniRocket features);
    ``bank_reuse`` and ``warm_start`` (for all of ``segments``) as in `train_model`.
    """
    train_segments = [segments[i] for i in train_idx]
    seen = {normalise_sentence(s) for seg in train_segments for s in seg.sentences}
    references = [[tokenize(s) for s in segments[i].sentences] for i in test_idx]
    ceiling = float(
        np.mean(
            [any(normalise_sentence(s) in seen for s in segments[i].sentences) for i in test_idx]
        )
    )
    subjects = learn_subject_phrases(tokenize(s) for seg in train_segments for s in seg.sentences)

    def meaning(text: str) -> tuple[str, ...]:
        return meaning_key(split_subject(tokenize(text), subjects)[1])

    labelled = all(segments[i].label for i in [*train_idx, *test_idx])
    label_index = (
        LabelIndex(
            [meaning(t) for seg in train_segments for t in seg.sentences],
            [str(seg.label) for seg in train_segments for _ in seg.sentences],
        )
        if labelled
        else None
    )

    def score(
        name: str,
        tops: list[list[str]],
        correct: list[bool],
        shown: list[list[float]] | None,
        not_sure: list[bool] | None,
        n_symbols: int,
        train_seconds: float,
        timings: list[float],
    ) -> EvaluationResult:
        label_correct = shown_correct = None
        if label_index is not None:
            # Every shown sentence judged by label accuracy's rule; the top one is label acc.
            shown_correct = [
                [label_index.label_of(meaning(text)) == segments[i].label for text in top[:k]]
                for top, i in zip(tops, test_idx, strict=True)
            ]
            label_correct = [bool(hits) and hits[0] for hits in shown_correct]
        else:
            # No labels: a shown sentence is right when the clip's own crowd said its meaning.
            said = [{meaning(ref) for ref in segments[i].sentences} for i in test_idx]
            shown_correct = [
                [meaning(text) in own for text in top[:k]]
                for top, own in zip(tops, said, strict=True)
            ]
        examples = [
            {"clip": segments[i].clip, "references": segments[i].sentences, "top": top}
            for top, i in list(zip(tops, test_idx, strict=True))[:5]
        ]
        return EvaluationResult(
            config=name,
            report=evaluate_sentences(
                [[normalise_sentence(t).split() for t in top] for top in tops],
                references,
                k,
                correct,
                label_correct=label_correct,
                top_k_meanings=[[meaning(t) for t in top] for top in tops],
                top_probabilities=[p[0] if p else 0.0 for p in shown] if shown else None,
                shown_probabilities=shown,
                shown_correct=shown_correct if shown is not None else None,
                not_sure=not_sure,
            ),
            n_train_segments=len(train_idx),
            n_symbols=n_symbols,
            ceiling=ceiling,
            train_seconds=train_seconds,
            describe_ms_p50=float(np.median(timings) * 1e3) if timings else 0.0,
            examples=examples,
            ranks=[
                first_correct_rank([normalise_sentence(t).split() for t in top[:k]], refs)
                for top, refs in zip(tops, references, strict=True)
            ],
            right_when="label" if label_index is not None else "crowd",
        )

    results = []
    for config in configs:
        model = train_model(
            train_segments,
            [features[i] for i in train_idx],
            config,
            feature_config,
            random_state=seed,
            n_jobs=n_jobs,
            scheduler_address=scheduler_address,
            progress=progress,
            bank_reuse=bank_reuse,
            on_progress=on_progress,
            warm_start=warm_start.subset(train_idx) if warm_start is not None else None,
        )
        if on_model is not None:
            on_model(config.name, model)
        tops, correct, timings = [], [], []
        shown: list[list[float]] = []
        flags: list[bool] = []
        for i in test_idx:
            started = time.perf_counter()
            description = model.describer.describe(features[i], k)
            timings.append(time.perf_counter() - started)
            tops.append([text for text, _ in description.sentences])
            shown.append([p for _, p in description.sentences])
            flags.append(description.not_sure)
            symbol = description.symbols[0][0]
            correct.append(symbol_is_correct(model, symbol, train_segments, segments[i]))
        results.append(
            score(
                config.name,
                tops,
                correct,
                shown,
                flags,
                model.describer.n_symbols,
                float(model.meta["trained_seconds"]),
                timings,
            )
        )
    peers: list[tuple[str, NearestNeighbourDescriber | RocketNeighbourDescriber]] = []
    if with_retrieval:
        peers += [
            ("retrieval", NearestNeighbourDescriber(fps=feature_config.fps)),
            ("retrieval-rocket", RocketNeighbourDescriber(random_state=seed)),
        ]
    for name, peer in peers:
        started = time.perf_counter()
        peer.fit([features[i] for i in train_idx], [s.sentences for s in train_segments])
        train_seconds = time.perf_counter() - started
        tops, correct, timings = [], [], []
        for i in test_idx:
            started = time.perf_counter()
            retrieved = peer.describe(features[i], k)
            timings.append(time.perf_counter() - started)
            tops.append(retrieved.sentences)
            correct.append(_neighbours_correct(retrieved.neighbours, train_segments, segments[i]))
        results.append(score(name, tops, correct, None, None, 0, train_seconds, timings))
    return results


def _neighbours_correct(
    neighbours: Sequence[int], train_segments: Sequence[PairsSegment], test: PairsSegment
) -> bool:
    """The retrieval peer's 'symbol': its neighbours' majority label (as `symbol_is_correct`)."""
    if test.label is not None:
        labels = Counter(train_segments[n].label for n in neighbours)
        return labels.most_common(1)[0][0] == test.label
    references = {normalise_sentence(s) for s in test.sentences}
    said = {normalise_sentence(s) for n in neighbours for s in train_segments[n].sentences}
    return bool(references & said)
