"""How well the shown probability of the top sentence separates right answers from wrong ones.

For each shared data set (the folds of bench_accuracy.py), ``default`` describes every held-out
segment; a top sentence is right by label accuracy's rule. The table gives the AUROC of the top
sentence's probability, the flag rates of today's ``not_sure``, and the rates a plain threshold
("flag when the top sentence is below t") would reach: which share of wrong tops it flags, and
which share of right ones. Issue 16's target is >= 60 % of wrong tops at <= 10 % of right ones;
the rows show whether any threshold could reach it.

    python bench/bench_not_sure.py [--data ../shared/data] [--only crowd-folds]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from bench_accuracy import DATA_SETS, DEFAULT, REPO, data_sets  # noqa: E402 (sets sys.path)

from app.learning.evaluation import LabelIndex  # noqa: E402
from app.motion.features import FeatureConfig  # noqa: E402
from app.training import evaluating, trained_model  # noqa: E402

THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9)


def auroc(scores: np.ndarray, positive: np.ndarray) -> float | None:
    """P(a right answer's score > a wrong one's), ties half (Mann-Whitney)."""
    right, wrong = scores[positive], scores[~positive]
    if not len(right) or not len(wrong):
        return None
    above = (right[:, None] > wrong[None, :]).mean()
    tied = (right[:, None] == wrong[None, :]).mean()
    return float(above + 0.5 * tied)


def share(flags: np.ndarray) -> str:
    return f"{flags.mean():.2f}" if len(flags) else "-"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--only", choices=DATA_SETS, action="append")
    args = parser.parse_args()
    columns = ["data", "segs", "wrong tops", "AUROC", "not_sure: wrong / right"]
    columns += [f"p < {t}: wrong / right" for t in THRESHOLDS]
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    with tempfile.TemporaryDirectory() as tmp:
        for name, segments, features, folds, _ in data_sets(args.data, Path(tmp), args.only):
            top, right, flagged = [], [], []
            for train, test in folds:
                models: list[trained_model.TrainedModel] = []
                evaluating.evaluate_split(
                    segments,
                    features,
                    train,
                    test,
                    [DEFAULT],
                    FeatureConfig(),
                    k=5,
                    n_jobs=2,
                    on_model=lambda _, model, kept=models: kept.append(model),
                )
                describer = models[0].describer
                trained = [segments[i] for i in train]
                labels = LabelIndex(
                    [describer.meaning(t) for s in trained for t in s.sentences],
                    [str(s.label) for s in trained for _ in s.sentences],
                )
                for i in test:
                    description = describer.describe(features[i], 5)
                    flagged.append(description.not_sure)
                    if not description.sentences:
                        top.append(0.0)
                        right.append(False)
                        continue
                    text, probability = description.sentences[0]
                    top.append(probability)
                    right.append(labels.label_of(describer.meaning(text)) == segments[i].label)
            p, ok, flags = np.array(top), np.array(right), np.array(flagged)
            area = auroc(p, ok)
            cells = [
                name,
                str(len(ok)),
                str(int((~ok).sum())),
                "-" if area is None else f"{area:.2f}",
                f"{share(flags[~ok])} / {share(flags[ok])}",
            ]
            cells += [f"{share((p < t)[~ok])} / {share((p < t)[ok])}" for t in THRESHOLDS]
            print("| " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
