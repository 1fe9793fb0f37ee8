"""Evaluating configurations the paper's way: train on one part, describe the held-out
segments, score top-k (BLEU, ROUGE-L, accuracy at k, label accuracy, calibration), beside the
nearest-neighbour peers on the same split.
"""

from __future__ import annotations

import logging
import os
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.errors import InvalidInput
from app.learning.describer import WarmStart
from app.learning.describer_config import DescriberConfig
from app.learning.evaluation import (
    EvaluationReport,
    LabelIndex,
    evaluate_sentences,
    first_correct_rank,
)
from app.learning.phrasing import learn_subject_phrases, meaning_key, split_subject
from app.learning.retrieval import NearestNeighbourDescriber, RocketNeighbourDescriber
from app.learning.text import normalise_sentence, tokenize
from app.motion.features import FeatureConfig
from app.training.dataset import (
    PairsSegment,
    load_segment_features,
    read_pairs,
)
from app.training.trained_model import DEFAULT_FEATURES, TrainedModel, train_model

log = logging.getLogger(__name__)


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
    return _segments_correct(model.describer.symbol_segments[symbol], train_segments, test)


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
    neighbours on segment summaries), ``retrieval-rocket`` (on MiniRocket features) and
    ``retrieval-descriptors`` (the nearest segment in the motion descriptors);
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
            (
                "retrieval-descriptors",
                NearestNeighbourDescriber(1, fps=feature_config.fps, representation="descriptors"),
            ),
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
            correct.append(_segments_correct(retrieved.neighbours, train_segments, segments[i]))
        results.append(score(name, tops, correct, None, None, 0, train_seconds, timings))
    return results


def _segments_correct(
    members: Sequence[int], train_segments: Sequence[PairsSegment], test: PairsSegment
) -> bool:
    """Whether training segments ``members`` (a symbol's, or the retrieval peer's neighbours)
    stand for the test segment's motion, by `symbol_is_correct`'s rule."""
    if test.label is not None:
        labels = Counter(train_segments[n].label for n in members)
        return labels.most_common(1)[0][0] == test.label
    references = {normalise_sentence(s) for s in test.sentences}
    said = {normalise_sentence(s) for n in members for s in train_segments[n].sentences}
    return bool(references & said)
