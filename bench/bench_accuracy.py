"""Sentence accuracy of the `paper` and `default` configurations on the shared real data.

Bandai-Namco dataset 1: pairs built by scripts/build_pairs_bandai.py, validated across styles
(a style is one recording session): four folds, each holding out whole styles. CMU: the split
column of scripts/build_pairs_cmu.py (subject 7 held out). Prints one table; figures feed
docs/accuracy.md.

    python bench/bench_accuracy.py [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))

import build_pairs_bandai  # noqa: E402
import build_pairs_cmu  # noqa: E402

from app.learning.describer import PRESETS  # noqa: E402
from app.learning.evaluation import evaluate_sentences  # noqa: E402
from app.learning.text import tokenize  # noqa: E402
from app.motion.features import FeatureConfig  # noqa: E402
from app.training import service  # noqa: E402
from app.training.dataset import load_segment_features, read_pairs  # noqa: E402

STYLE_FOLDS = (
    ("angry", "old", "childish", "feminine"),
    ("happy", "sad", "proud", "tired"),
    ("active", "musical", "giant", "chimpira"),
    ("not-confident", "masculinity"),
)


ABLATIONS = (
    PRESETS["default"],
    PRESETS["default"].replace(name="variance floor 1.0", min_covar=1.0),
    PRESETS["default"].replace(name="floor 0.5, 12 states", min_covar=0.5, n_states=12),
    PRESETS["default"].replace(
        name="floor 0.2, 12 states, PCA 12", min_covar=0.2, n_states=12, pca_components=12
    ),
    PRESETS["default"].replace(
        name="mean removed, floor 1e-3, 12 states, PCA 12",
        remove_sequence_mean=True,
        min_covar=1e-3,
        n_states=12,
        pca_components=12,
    ),
)


def folds_by_style(segments):  # type: ignore[no-untyped-def]
    styles = [re.match(r"dataset-1_[a-z-]+_([a-z-]+)_", s.clip)[1] for s in segments]
    for held_out in STYLE_FOLDS:
        test = [i for i, style in enumerate(styles) if style in held_out]
        yield [i for i in range(len(segments)) if i not in set(test)], test


def fold_by_split_column(segments):  # type: ignore[no-untyped-def]
    test = [i for i, s in enumerate(segments) if s.split == "test"]
    yield [i for i in range(len(segments)) if i not in set(test)], test


def run(name, segments, features, folds, config, k=5):  # type: ignore[no-untyped-def]
    started = time.perf_counter()
    top_k, references, correct, n_symbols = [], [], [], []
    for train, test in folds:
        train_segments = [segments[i] for i in train]
        model = service.train_model(
            train_segments, [features[i] for i in train], config, FeatureConfig(), n_jobs=2
        )
        n_symbols.append(model.describer.n_symbols)
        for i in test:
            description = model.describer.describe(features[i], k)
            top_k.append([text.split() for text, _ in description.sentences])
            references.append([tokenize(s) for s in segments[i].sentences])
            symbol = description.symbols[0][0]
            correct.append(service.symbol_is_correct(model, symbol, train_segments, segments[i]))
    report = evaluate_sentences(top_k, references, k, correct)
    accuracy = " | ".join(f"{a:.2f}" for a in report.accuracy_at_k)
    print(
        f"| {name} | {config.name} | {report.n_segments} | {np.mean(n_symbols):.0f} | {accuracy} | "
        f"{report.bleu4:.2f} | {report.rouge_l:.2f} | {report.symbol_accuracy:.2f} | "
        f"{time.perf_counter() - started:.0f} s |",
        flush=True,
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument(
        "--ablations", action="store_true", help="Bandai only: default with one setting changed"
    )
    args = parser.parse_args()
    print(
        "| data | config | test segments | symbols | acc@1 | acc@2 | acc@3 | acc@4 | acc@5 |"
        " BLEU-4 | ROUGE-L | symbol acc | time |"
    )
    print("|" + "---|" * 13)
    with tempfile.TemporaryDirectory() as tmp:
        for name, builder, clips, folds in (
            (
                "Bandai-1, 4-fold by style",
                build_pairs_bandai,
                args.data / "bandai-1",
                folds_by_style,
            ),
            ("CMU, subject 7 held out", build_pairs_cmu, args.data / "cmu", fold_by_split_column),
        ):
            pairs = Path(tmp) / f"{builder.__name__}.csv"
            with contextlib.redirect_stdout(io.StringIO()):
                builder.main([str(clips), "-o", str(pairs)])
            segments = read_pairs(pairs, split_column="split")
            features = load_segment_features(segments, clips, FeatureConfig())
            if args.ablations and builder is build_pairs_cmu:
                continue
            configs = (
                ABLATIONS
                if args.ablations
                else (
                    PRESETS["paper"],
                    PRESETS["default"].replace(
                        name="default, generation only", use_training_sentences=False
                    ),
                    PRESETS["default"],
                )
            )
            for config in configs:
                run(name, segments, features, list(folds(segments)), config)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
