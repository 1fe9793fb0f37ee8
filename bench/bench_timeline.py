"""Describe a long clip as a timeline: boundary F1 on joined Bandai clips, and CMU's long clips.

1. Joined Bandai clips, true boundaries known. A model is trained on the crowd-kit pairs of the
   training styles; for each held-out style, clips of 4 different actions (a seeded draw) are
   joined end to end (their feature rows concatenated) and described as a timeline. Scores:
   boundary precision / recall / F1 with a 0.3 s tolerance (each true boundary matched at most
   once), and the share of time whose timeline sentence describes the true action (the label
   of the training sentences nearest to it). Two peers in the same run: the motion's own
   suggested boundaries uncut (``app.motion.boundaries``), and a fixed 2-second grid.
2. CMU's long clips (subject 1, playground, 20-45 s, several motions each): a model trained on
   the other CMU clips describes each as a timeline, printed beside CMU's description.

    python bench/bench_timeline.py [--data ../shared/data] [--draws 5]
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import re
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))

import build_pairs_cmu  # noqa: E402

from app.learning.describer_config import PRESETS  # noqa: E402
from app.learning.evaluation import LabelIndex  # noqa: E402
from app.learning.phrasing import learn_subject_phrases, meaning_key, split_subject  # noqa: E402
from app.learning.text import tokenize  # noqa: E402
from app.learning.timeline import describe_timeline  # noqa: E402
from app.motion.boundaries import suggest_boundaries  # noqa: E402
from app.motion.features import FeatureConfig  # noqa: E402
from app.training import trained_model  # noqa: E402
from app.training.dataset import clip_features, load_segment_features, read_pairs  # noqa: E402

TOLERANCE_S = 0.3
FPS = FeatureConfig().fps


def boundary_scores(predicted: list[float], truth: list[float]) -> tuple[int, int, int]:
    """(true positives, predicted, true): greedy one-to-one matching within the tolerance."""
    unmatched = list(truth)
    hits = 0
    for t in predicted:
        near = [u for u in unmatched if abs(u - t) <= TOLERANCE_S]
        if near:
            unmatched.remove(min(near, key=lambda u: abs(u - t)))
            hits += 1
    return hits, len(predicted), len(truth)


def f1(hits: int, n_predicted: int, n_true: int) -> tuple[float, float, float]:
    precision = hits / n_predicted if n_predicted else 0.0
    recall = hits / n_true if n_true else 0.0
    score = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return precision, recall, score


def joined_bandai(data: Path, draws: int) -> None:
    pairs = data / "crowd-kit" / "bandai-1-pairs.csv"
    clips = data / "bandai-1"
    segments = read_pairs(pairs, split_column="split")
    train = [s for s in segments if s.split == "train"]
    model = trained_model.train_model(
        train, load_segment_features(train, clips, FeatureConfig()), PRESETS["default"],
        FeatureConfig(), n_jobs=2,
    )  # fmt: skip
    subjects = learn_subject_phrases(tokenize(t) for s in train for t in s.sentences)

    def meaning(text: str) -> tuple[str, ...]:
        return meaning_key(split_subject(tokenize(text), subjects)[1])

    index = LabelIndex(
        [meaning(t) for s in train for t in s.sentences],
        [str(s.label) for s in train for _ in s.sentences],
    )
    test = [s for s in segments if s.split == "test"]
    by_style: dict[str, list] = {}
    for s in test:
        style = re.match(r"dataset-1_[a-z-]+_([a-z-]+)_", s.clip)[1]  # type: ignore[index]
        by_style.setdefault(style, []).append(s)
    rng = np.random.default_rng(0)
    totals = {name: [0, 0, 0] for name in ("timeline", "suggested boundaries", "2 s grid")}
    covered = Counter[str]()
    for _style, pool in sorted(by_style.items()):
        labels = sorted({str(s.label) for s in pool})
        for _ in range(draws):
            actions = rng.choice(len(labels), size=min(4, len(labels)), replace=False)
            picks = [
                pool[next(i for i in rng.permutation(len(pool)) if pool[i].label == labels[a])]
                for a in actions
            ]
            parts = [clip_features(clips / s.clip, FeatureConfig()) for s in picks]
            features = np.concatenate(parts)
            ends = np.cumsum([len(p) for p in parts]) / FPS
            truth = ends[:-1].tolist()
            entries = describe_timeline(model.describer, features, k=1)
            predicted = {
                "timeline": [e.start_s for e in entries[1:]],
                "suggested boundaries": suggest_boundaries(features, FPS, min_gap_s=0.5),
                "2 s grid": list(np.arange(2.0, len(features) / FPS, 2.0)),
            }
            for name, times in predicted.items():
                for i, v in enumerate(boundary_scores(times, truth)):
                    totals[name][i] += v
            # Share of time described with the right action.
            starts = np.concatenate([[0.0], ends[:-1]])
            for e in entries:
                label = index.label_of(meaning(e.description.sentences[0][0]))
                for s, a, b in zip(picks, starts, ends, strict=True):
                    overlap = max(0.0, min(b, e.end_s) - max(a, e.start_s))
                    covered["right" if label == s.label else "wrong"] += overlap
    print("| boundaries on joined Bandai clips (4 actions, held-out styles) | precision | recall |"
          " F1 (0.3 s) |")  # fmt: skip
    print("|---|---|---|---|")
    for name, (hits, n_predicted, n_true) in totals.items():
        p, r, score = f1(hits, n_predicted, n_true)
        print(f"| {name} | {p:.2f} | {r:.2f} | {score:.2f} |")
    share = covered["right"] / max(sum(covered.values()), 1e-9)
    print(f"\nshare of time whose timeline sentence names the true action: {share:.2f}")


def cmu_long_clips(data: Path) -> None:
    clips = data / "cmu"
    with tempfile.TemporaryDirectory() as tmp:
        pairs = Path(tmp) / "cmu.csv"
        with contextlib.redirect_stdout(io.StringIO()):
            build_pairs_cmu.main([str(clips), "-o", str(pairs)])
        segments = read_pairs(pairs)
    long = [s for s in segments if s.clip.startswith("001_")]
    train = [s for s in segments if not s.clip.startswith("001_")]
    model = trained_model.train_model(
        train, load_segment_features(train, clips, FeatureConfig()), PRESETS["default"],
        FeatureConfig(), n_jobs=2,
    )  # fmt: skip
    descriptions = {}
    with (clips / "descriptions.csv").open() as f:
        for row in csv.DictReader(f):
            descriptions[f"{int(row['Subject']):03d}_{int(row['Trial #']):02d}.bvh"] = row[
                "Motion Description"
            ]
    print("\n| CMU clip | CMU's description | timeline (start s: top sentence) |")
    print("|---|---|---|")
    for s in long:
        features = clip_features(clips / s.clip, FeatureConfig())
        entries = describe_timeline(model.describer, features, k=1)
        steps = "; ".join(f"{e.start_s:.1f}: {e.description.sentences[0][0]}" for e in entries)
        print(f"| {s.clip} | {descriptions.get(s.clip, '?')} | {steps} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--draws", type=int, default=5, help="joined sequences per style")
    args = parser.parse_args()
    joined_bandai(args.data, args.draws)
    cmu_long_clips(args.data)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
