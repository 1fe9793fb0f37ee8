"""Incremental retraining: a retrain after 20 new sentences against a full retrain, same run.

A training run (`app.training.runs.execute_run`) fits twice: the held-out evaluation (a model
trained without a fifth of the clips, with its calibration folds) and the model itself (with
its folds). This bench does exactly those two fits with `pipeline.evaluate_split` and
`pipeline.train_model`, the default configuration, on a generated dataset of ``--segments``
segments (``--segments / 4`` clips of 4 segments, 13 actions, 3 sentences each from the demo
grammar, labelled with their action):

1. cold: an empty fit cache (the baseline: every HMM is fitted);
2. the same data again, warm cache (nothing changed: the floor of a retrain);
3. ``--new`` sentences added to as many existing segments (the crowd writing more for clips
   already segmented), warm cache: the incremental retrain, and a cold retrain of that same
   data, to compare time and held-out scores;
4. ``--new`` sentences on new segments (``--new / 4`` new clips): the front end is fitted on
   every segment, so every HMM's inputs change; warm cache and cold, to show that case too.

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
from app.training import pipeline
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


def retrain(
    segments: list[PairsSegment], features: list[np.ndarray], cache: FitCache
) -> tuple[float, dict[str, float]]:
    """Seconds of the run's two fits, and the held-out scores."""
    config = PRESETS["default"]
    started = time.perf_counter()
    train_idx, test_idx = pipeline.split_segments(
        segments, test_fraction=0.2, use_split_column=False, seed=0
    )
    [result] = pipeline.evaluate_split(
        segments, features, train_idx, test_idx, [config], n_jobs=2, bank_reuse=cache
    )
    pipeline.train_model(
        segments, features, config, pipeline.DEFAULT_FEATURES, n_jobs=2, bank_reuse=cache
    )
    seconds = time.perf_counter() - started
    cache.prune()
    report = result.report
    return seconds, {
        "acc1": report.accuracy_at_k[0],
        "label": report.label_accuracy if report.label_accuracy is not None else float("nan"),
        "fits": cache.stored,
        "reused": cache.hits,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=1000)
    parser.add_argument("--new", type=int, default=20)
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

    rows: list[tuple[str, float, dict[str, float]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        cache_dir = Path(tmp) / "fits"

        def run(name: str, segs: list[PairsSegment], feats: list[np.ndarray], warm: bool) -> None:
            cache = FitCache(cache_dir if warm else Path(tmp) / f"cold-{len(rows)}")
            seconds, scores = retrain(segs, feats, cache)
            rows.append((name, seconds, scores))
            print(f"  {name}: {seconds:.1f} s", flush=True)

        run("full retrain (cold cache), the baseline", segments, features, warm=False)
        # Warm the shared cache with the run the next ones start from.
        retrain(segments, features, FitCache(cache_dir))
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
    print(f"load average {os.getloadavg()[0]:.2f} at the end\n")
    base = rows[0][1]
    print(
        "| retrain | wall s | vs full retrain | HMMs fitted | HMMs reused "
        "| held-out acc@1 | held-out label acc |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, seconds, scores in rows:
        print(
            f"| {name} | {seconds:.1f} | {seconds / base:.2f}x | {scores['fits']:.0f} "
            f"| {scores['reused']:.0f} | {scores['acc1']:.3f} | {scores['label']:.3f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
