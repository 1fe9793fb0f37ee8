"""Whether a run's new model may replace the active one (no silent downgrades), and the
held-out evaluation that decides it.

The run trains a model without some clips and scores it on them (`held_out_metrics`): the clips
the active model never saw when there are enough of them, else a random fifth. `judge` then
compares the two models on the held-out segments neither was trained on.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from app.learning.describer import WarmStart
from app.learning.describer_config import DescriberConfig
from app.learning.evaluation import accuracy_at_k, first_correct_rank
from app.learning.text import normalise_sentence, tokenize
from app.training import evaluating, trained_model
from app.training.dataset import PairsSegment
from app.training.fit_cache import FitCache
from app.training.models import ModelVersion
from app.training.run_dataset import RunDataset
from app.training.run_place import RunPlace
from app.training.trained_model import TrainedModel

# Held-out segments a new model needs before it may replace the active one: with fewer, one
# segment moves accuracy by more than 5 points and "not worse" means nothing.
MIN_JUDGE_SEGMENTS = 20
# Below this there is no meaningful held-out part: train on all, report metrics as unavailable.
MIN_EVAL_SEGMENTS = 6
MIN_EVAL_CLIPS = 3
TEST_FRACTION = 0.2
EVAL_K = 5
# How a run is judged when there are enough new clips: on those the active model never saw.
FRESH_CLIPS = "clips the active model has not seen"


def judge(
    data: RunDataset,
    metrics: dict[str, Any],
    previous: tuple[ModelVersion, TrainedModel] | None,
) -> tuple[bool, str]:
    """Whether the new model may become active, and why (no silent downgrades).

    The first model is activated (there is nothing to downgrade). Afterwards a new model
    needs ``MIN_JUDGE_SEGMENTS`` held-out segments that the active model was not trained on
    either (`_held_out_split` prefers such clips), and on those segments a mean accuracy@1..k
    at least the active model's.
    """
    if previous is None:
        return True, "no active model could be compared (none yet, or its file is unreadable)"
    version, active = previous
    test_ids = metrics.get("test_segment_ids") or []
    if len(test_ids) < MIN_JUDGE_SEGMENTS:
        return False, (
            f"kept inactive: {len(test_ids)} held-out segments, {MIN_JUDGE_SEGMENTS} are needed "
            f"to judge it against the active version {version.id}; activate it by hand if you "
            "trust it"
        )
    seen = set(active.meta.get("segment_ids") or [])
    ranks = dict(zip(test_ids, metrics.get("test_first_correct_ranks") or [], strict=False))
    unseen = [i for i in test_ids if i not in seen]
    if len(unseen) < MIN_JUDGE_SEGMENTS:
        return False, (
            f"kept inactive: {len(unseen)} held-out segments are new to the active version "
            f"{version.id}, {MIN_JUDGE_SEGMENTS} are needed to judge the two fairly (segments a "
            "model was trained on flatter it); activate it by hand if you trust it"
        )
    position = {segment_id: i for i, segment_id in enumerate(data.segment_ids)}
    rows = [position[i] for i in unseen if i in position]
    try:
        old = _mean_accuracy(
            active, [data.features[i] for i in rows], [data.segments[i] for i in rows]
        )
    except ValueError as e:  # the active model cannot read today's features
        return True, f"the active version {version.id} cannot describe these segments ({e})"
    new = _mean_accuracy_of_ranks([ranks.get(data.segment_ids[i]) for i in rows])
    metrics["compared_with"] = {
        "version": version.id,
        "n_segments": len(rows),
        "mean_accuracy_active": round(old, 4),
    }
    if new + 1e-9 < old:
        return False, (
            f"kept inactive: mean accuracy@1..{EVAL_K} {new:.3f} on {len(rows)} held-out segments "
            f"is below the active version {version.id}'s {old:.3f} on the same segments"
        )
    return True, (
        f"mean accuracy@1..{EVAL_K} {new:.3f} on {len(rows)} held-out segments, active version "
        f"{version.id} had {old:.3f}"
    )


def _mean_accuracy_of_ranks(ranks: list[int | None]) -> float:
    """Mean over k = 1..EVAL_K of the share of segments with a reference in the top k."""
    if not ranks:
        return 0.0
    return float(np.mean(accuracy_at_k(ranks, EVAL_K)))


def _mean_accuracy(
    model: TrainedModel, features: list[np.ndarray], segments: list[PairsSegment]
) -> float:
    """Mean accuracy@1..EVAL_K of a trained model on these segments."""
    ranks = []
    for f, segment in zip(features, segments, strict=True):
        top = [
            normalise_sentence(t).split() for t, _ in model.describer.describe(f, EVAL_K).sentences
        ]
        ranks.append(first_correct_rank(top, [tokenize(r) for r in segment.sentences]))
    return _mean_accuracy_of_ranks(ranks)


def _held_out_split(
    data: RunDataset, previous: tuple[ModelVersion, TrainedModel] | None, seed: int
) -> tuple[list[int], list[int], str]:
    """(train, test, how): the clips the active model never saw when they are enough to judge
    the new model against it on fair terms, else a random fifth of the clips."""
    if previous is not None:
        seen = set(previous[1].meta.get("segment_ids") or [])
        seen_clips = {
            s.clip for s, i in zip(data.segments, data.segment_ids, strict=True) if i in seen
        }
        fresh = [k for k, s in enumerate(data.segments) if s.clip not in seen_clips]
        rest = [k for k in range(len(data.segments)) if k not in set(fresh)]
        if len(fresh) >= MIN_JUDGE_SEGMENTS and len(rest) >= MIN_EVAL_SEGMENTS:
            return rest, fresh, FRESH_CLIPS
    train_idx, test_idx = evaluating.split_segments(
        data.segments, test_fraction=TEST_FRACTION, use_split_column=False, seed=seed
    )
    return train_idx, test_idx, "held-out clips"


def held_out_metrics(
    data: RunDataset,
    config: DescriberConfig,
    place: RunPlace,
    on_progress: Callable[[str, float], None],
    previous: tuple[ModelVersion, TrainedModel] | None = None,
    bank_reuse: FitCache | None = None,
    warm_start: WarmStart | None = None,
    *,
    seed: int,
) -> dict[str, Any]:
    """Metrics of a model trained without some clips, on those clips (as `evaluate` does).

    The model is warm-started only when the test clips are ones the active model never saw:
    a start from a model that trained on them would carry them into the judge's model.
    """
    n_clips = len({s.clip for s in data.segments})
    if len(data.segments) < MIN_EVAL_SEGMENTS or n_clips < MIN_EVAL_CLIPS:
        return {
            "evaluation": "unavailable",
            "reason": (
                f"{len(data.segments)} segments from {n_clips} clips; holding out needs at least "
                f"{MIN_EVAL_SEGMENTS} segments from {MIN_EVAL_CLIPS} clips, so the model was "
                "trained on all of them without a test"
            ),
        }
    train_idx, test_idx, how = _held_out_split(data, previous, seed)
    [result] = evaluating.evaluate_split(
        data.segments,
        data.features,
        train_idx,
        test_idx,
        [config],
        trained_model.DEFAULT_FEATURES,
        k=EVAL_K,
        seed=seed,
        n_jobs=place.n_jobs,
        scheduler_address=place.scheduler_address,
        on_progress=on_progress,
        bank_reuse=bank_reuse,
        warm_start=warm_start if how == FRESH_CLIPS else None,
    )
    scores = {name: _plain(value) for name, value in result.as_dict().items()}
    scores["eval_n_symbols"] = scores.pop("n_symbols")  # of the model trained without the test
    scores.pop("n_segments")  # = n_test_segments
    return {
        "evaluation": how,
        "k": EVAL_K,
        "n_test_segments": len(test_idx),
        **scores,
        "test_segment_ids": [data.segment_ids[i] for i in test_idx],
        "test_first_correct_ranks": result.ranks,
    }


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars to Python numbers, NaN to None."""
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
