"""How well the shown probability of the top sentence separates right answers from wrong ones.

For each shared data set (the folds of bench_accuracy.py), ``default`` describes every held-out
segment; a top sentence is right by label accuracy's rule. The table gives the AUROC of the top
sentence's probability, the flag rates of today's ``not_sure``, and the rates a plain threshold
("flag when the top sentence is below t") would reach: which share of wrong tops it flags, and
which share of right ones. Issue 16's target is >= 60 % of wrong tops at <= 10 % of right ones;
the rows show whether any threshold could reach it. A second table gives the AUROC of other
signals the describer has about each segment (how clearly the fused recognition chose its top
symbol, whether the two experts agree on it, the HMM's per-frame likelihood of it, how close the
motion is to that symbol's nearest training segment), alone and combined by a logistic model
fitted on the very segments it is scored on: a bound that no honest combination can beat.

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
from app.motion.descriptors import segment_descriptor  # noqa: E402
from app.motion.features import FeatureConfig  # noqa: E402
from app.training import evaluating, trained_model  # noqa: E402

THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9)
SIGNALS = ("probability", "posterior margin", "experts agree", "HMM per frame", "closeness")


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
    signal_rows: list[tuple[str, np.ndarray, np.ndarray]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, segments, features, folds, _ in data_sets(args.data, Path(tmp), args.only):
            top, right, flagged = [], [], []
            signals: list[list[float]] = []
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
                        signals.append([0.0] * len(SIGNALS))
                        continue
                    text, probability = description.sentences[0]
                    top.append(probability)
                    right.append(labels.label_of(describer.meaning(text)) == segments[i].label)
                    signals.append([probability, *other_signals(describer, features[i])])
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
            signal_rows.append((name, np.array(signals), ok))
    print(
        "\n| data | "
        + " | ".join(f"AUROC: {s}" for s in SIGNALS)
        + " | AUROC: all, fitted on these segments | wrong flagged at 10 % of right, all |"
    )
    print("|" + "---|" * (len(SIGNALS) + 3))
    for name, x, ok in signal_rows:
        areas = [auroc(x[:, j], ok) for j in range(x.shape[1])]
        fitted = in_sample_fit(x, ok)
        cells = [name] + ["-" if a is None else f"{a:.2f}" for a in areas]
        if fitted is None or ok.all() or not ok.any():
            cells += ["-", "-"]
        else:
            cut = np.quantile(fitted[ok], 0.10)
            cells += [f"{auroc(fitted, ok):.2f}", f"{(fitted[~ok] < cut).mean():.2f}"]
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


def other_signals(describer, features: np.ndarray) -> list[float]:  # type: ignore[no-untyped-def]
    """What else the describer knows of one segment (higher: more likely right)."""
    log_likelihoods = describer.symbol_log_likelihoods(features)
    posterior = describer._posterior(log_likelihoods, features)
    top = int(np.argmax(posterior))
    ranked = np.sort(posterior)[::-1]
    descriptor = segment_descriptor(features, describer.fps)
    agree = float(int(np.argmax(describer.descriptor_model.score(descriptor))) == top)
    agree *= float(int(np.argmax(log_likelihoods)) == top)
    closeness = -np.inf
    neighbours = describer.neighbours
    if neighbours is not None and len(neighbours.members[top]):
        z = (descriptor - neighbours.mean) / neighbours.scale
        members = neighbours.z[neighbours.members[top]]
        distance = np.log1p((z - members) ** 2 / neighbours.variance).sum(axis=1)
        closeness = -float(distance.min())
    return [
        float(ranked[0] - (ranked[1] if len(ranked) > 1 else 0.0)),
        agree,
        float(log_likelihoods[top] / max(len(features), 1)),
        closeness,
    ]


def in_sample_fit(x: np.ndarray, ok: np.ndarray) -> np.ndarray | None:
    """Scores of a logistic model of rightness on the standardised signals, fitted on the same
    segments (optimistic on purpose: an upper bound)."""
    from scipy.optimize import minimize

    finite = np.where(np.isfinite(x), x, np.nan)
    columns = np.nan_to_num(finite - np.nanmean(finite, axis=0), nan=0.0)
    spread = columns.std(axis=0)
    columns = columns / np.where(spread > 0, spread, 1.0)
    y = ok.astype(float)
    if y.min() == y.max():
        return None

    def loss(w: np.ndarray) -> float:
        z = columns @ w[:-1] + w[-1]
        return float(np.mean(np.logaddexp(0.0, z) - y * z) + 1e-3 * (w[:-1] @ w[:-1]))

    w = minimize(loss, np.zeros(columns.shape[1] + 1), method="L-BFGS-B").x
    scores: np.ndarray = columns @ w[:-1] + w[-1]
    return scores


if __name__ == "__main__":
    sys.exit(main())
