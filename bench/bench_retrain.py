"""Incremental retraining: a retrain after 20 new sentences against a full retrain, same run.

A training run (`app.training.runs.execute_run`) fits twice: the held-out evaluation (a model
trained without a fifth of the clips, with its calibration folds) and the model itself (with
its folds). This bench does exactly those two fits with `evaluating.evaluate_split` and
`trained_model.train_model`, the default configuration, on a generated dataset of ``--segments``
segments (``--segments / 4`` clips of 4 segments, 13 actions, 3 sentences each from the demo
grammar, labelled with their action):

1. cold: an empty fit cache (the baseline: every HMM is fitted);
2. the same data again, warm cache (nothing changed: the floor of a retrain);
3. ``--new`` sentences added to as many existing segments (the crowd writing more for clips
   already segmented), warm cache: the incremental retrain, and a cold retrain of that same
   data, to compare time and held-out scores;
4. ``--new`` sentences on new segments (``--new / 4`` new clips): the front end is fitted on
   every segment, so every HMM's inputs change; warm cache and cold, and warm cache with the
   model warm-started from the starting point's (`Describer.fit(warm_start=...)`: the earlier
   states realigned, ``warm_iter`` iterations). The evaluation is not warm-started (its test
   clips are ones that model trained on, so a run would not either). Whether the warm model is
   as good: cold and warm-started models of the grown data scored on ``--unseen`` segments of
   clips no model saw.

    .venv/bin/python bench/bench_retrain.py [--segments 1000] [--new 20]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from app.demo.synthetic import ACTIONS, DEMO_SENTENCES, make_motion
from app.learning.describer_config import PRESETS
from app.motion.features import FeatureConfig, extract_features
from app.training import evaluating, trained_model
from app.training.dataset import PairsSegment
from app.training.fit_cache import FitCache


def make_segments(
    n: int, rng: np.random.Generator, first_clip: int = 0
) -> tuple[list[PairsSegment], list[np.ndarray]]:
    actions = sorted(ACTIONS)
    segments, features = [], []
    for i in range(n):
        action = actions[int(rng.integers(len(actions)))]
        motion = make_motion(action, rng=rng, duration_s=float(rng.uniform(2.0, 4.0)))
        features.append(extract_features(motion, FeatureConfig()))
        sentences = [str(s) for s in rng.choice(DEMO_SENTENCES[action], size=3, replace=False)]
        clip = f"clip{first_clip + i // 4}.bvh"
        segments.append(PairsSegment(clip, float(i % 4), float(i % 4 + 1), sentences, label=action))
    return segments, features


def identities(segments: list[PairsSegment]) -> list[tuple[str, float | None]]:
    return [(s.clip, s.start_s) for s in segments]


def retrain(
    segments: list[PairsSegment],
    features: list[np.ndarray],
    cache: FitCache,
    previous: tuple[trained_model.TrainedModel, list[PairsSegment]] | None = None,
    fresh_split: bool = False,
    warm_start: bool = True,
) -> tuple[float, dict[str, float], trained_model.TrainedModel]:
    """Seconds of the run's two fits, the held-out scores and the model. With ``previous``
    (a model and the segments it was trained on), the final model is warm-started from it; the
    evaluation too with ``fresh_split``, which holds out the clips ``previous`` never saw (as a
    run does when they are enough to judge on), else a random fifth of the clips, evaluated
    cold (a start from a model that trained on the test clips would carry them in).
    ``warm_start=False``: ``previous`` only chooses the split."""
    config = PRESETS["default"]
    started = time.perf_counter()
    warm = (
        trained_model.warm_start_from(previous[0], identities(previous[1]), identities(segments))
        if previous and warm_start
        else None
    )
    if fresh_split and previous is not None:
        seen = {s.clip for s in previous[1]}
        test_idx = [i for i, s in enumerate(segments) if s.clip not in seen]
        train_idx = [i for i, s in enumerate(segments) if s.clip in seen]
    else:
        train_idx, test_idx = evaluating.split_segments(
            segments, test_fraction=0.2, use_split_column=False, seed=0
        )
    [result] = evaluating.evaluate_split(
        segments,
        features,
        train_idx,
        test_idx,
        [config],
        n_jobs=2,
        bank_reuse=cache,
        warm_start=warm if fresh_split else None,
    )
    model = trained_model.train_model(
        segments,
        features,
        config,
        trained_model.DEFAULT_FEATURES,
        n_jobs=2,
        bank_reuse=cache,
        warm_start=warm,
    )
    seconds = time.perf_counter() - started
    cache.prune()
    report = result.report
    return (
        seconds,
        {
            "acc1": report.accuracy_at_k[0],
            "label": report.label_accuracy if report.label_accuracy is not None else float("nan"),
            "fits": cache.stored,
            "reused": cache.hits,
            "warm": model.meta["n_symbols_warm_started"],
        },
        model,
    )


def unseen_scores(
    train: tuple[list[PairsSegment], list[np.ndarray]],
    test: tuple[list[PairsSegment], list[np.ndarray]],
    previous: tuple[trained_model.TrainedModel, list[PairsSegment]] | None,
) -> dict[str, float]:
    """acc@1 and label acc on clips no model saw, of a model trained on ``train`` (cold, or
    warm-started from ``previous``)."""
    segments, features = train[0] + test[0], train[1] + test[1]
    warm = (
        trained_model.warm_start_from(previous[0], identities(previous[1]), identities(segments))
        if previous
        else None
    )
    n = len(train[0])
    [result] = evaluating.evaluate_split(
        segments,
        features,
        list(range(n)),
        list(range(n, len(segments))),
        [PRESETS["default"]],
        n_jobs=2,
        warm_start=warm,
    )
    label = result.report.label_accuracy
    return {
        "acc1": result.report.accuracy_at_k[0],
        "label": float("nan") if label is None else label,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=1000)
    parser.add_argument("--new", type=int, default=20)
    parser.add_argument("--unseen", type=int, default=300, help="segments of unseen clips")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    segments, features = make_segments(args.segments, rng)
    print(
        f"{len(segments)} segments, {os.cpu_count()} cpus, load average "
        f"{os.getloadavg()[0]:.2f} at start"
    )
    more = [PairsSegment(**{**vars(s), "sentences": list(s.sentences)}) for s in segments]
    for i in rng.choice(len(more), size=args.new, replace=False).tolist():
        unsaid = [t for t in DEMO_SENTENCES[str(more[i].label)] if t not in more[i].sentences]
        more[i].sentences.append(unsaid[0] if unsaid else f"a person moves, take {i}")
    added, added_features = make_segments(args.new, rng, first_clip=args.segments)
    grown, grown_features = segments + added, features + added_features
    unseen = make_segments(args.unseen, rng, first_clip=args.segments + args.new)

    rows: list[tuple[str, float, dict[str, float]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        cache_dir = Path(tmp) / "fits"

        def run(
            name: str,
            segs: list[PairsSegment],
            feats: list[np.ndarray],
            warm: bool,
            previous: tuple[trained_model.TrainedModel, list[PairsSegment]] | None = None,
            fresh_split: bool = False,
        ) -> None:
            cache = FitCache(cache_dir if warm else Path(tmp) / f"cold-{len(rows)}")
            seconds, scores, _ = retrain(segs, feats, cache, previous, fresh_split, warm)
            rows.append((name, seconds, scores))
            print(f"  {name}: {seconds:.1f} s", flush=True)

        run("full retrain (cold cache), the baseline", segments, features, warm=False)
        # Warm the shared cache with the run the next ones start from.
        _, _, start = retrain(segments, features, FitCache(cache_dir))
        run("same data again (warm cache)", segments, features, warm=True)
        run(f"+{args.new} sentences on existing segments (warm cache)", more, features, True)
        retrain(segments, features, FitCache(cache_dir))  # back to the starting point
        run(f"+{args.new} sentences on existing segments (cold)", more, features, warm=False)
        run(
            f"+{args.new} sentences on {args.new} new segments (warm cache)",
            grown,
            grown_features,
            True,
        )
        run(
            f"+{args.new} sentences on {args.new} new segments (cold)", grown, grown_features, False
        )
        retrain(segments, features, FitCache(cache_dir))  # back to the starting point
        run(
            f"+{args.new} sentences on {args.new} new segments (warm cache + warm start)",
            grown,
            grown_features,
            True,
            (start, segments),
        )
        retrain(segments, features, FitCache(cache_dir))  # back to the starting point
        run(
            f"+{args.new} sentences on {args.new} new segments (warm cache + warm start, "
            "the new clips held out as a run does)",
            grown,
            grown_features,
            True,
            (start, segments),
            fresh_split=True,
        )
        run(
            f"+{args.new} sentences on {args.new} new segments (cold, the new clips held out)",
            grown,
            grown_features,
            False,
            (start, segments),
            fresh_split=True,
        )
        print("  scoring on unseen clips ...", flush=True)
        cold_unseen = unseen_scores((grown, grown_features), unseen, None)
        warm_unseen = unseen_scores((grown, grown_features), unseen, (start, segments))
    print(f"load average {os.getloadavg()[0]:.2f} at the end\n")
    base = rows[0][1]
    print(
        "| retrain | wall s | vs full retrain | HMMs fitted | HMMs reused "
        "| model's symbols warm-started | held-out acc@1 | held-out label acc |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, seconds, scores in rows:
        print(
            f"| {name} | {seconds:.1f} | {seconds / base:.2f}x | {scores['fits']:.0f} "
            f"| {scores['reused']:.0f} | {scores['warm']:.0f} | {scores['acc1']:.3f} "
            f"| {scores['label']:.3f} |"
        )
    print(f"\nThe grown data's model on {args.unseen} segments of clips no model saw:\n")
    print("| model | acc@1 | label acc |")
    print("|---|---:|---:|")
    for name, scores in (("cold", cold_unseen), ("warm-started", warm_unseen)):
        print(f"| {name} | {scores['acc1']:.3f} | {scores['label']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
