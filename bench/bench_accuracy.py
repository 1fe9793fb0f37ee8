"""Sentence accuracy on the three shared data sets, every row measured in the same run.

- Bandai-1, simulated crowd: pairs from scripts/build_pairs_bandai.py, four folds that each hold
  out whole styles (a style is one recording session).
- Bandai-1, real crowd: ../shared/data/crowd-kit/bandai-1-pairs.csv (KIT Motion-Language
  annotators' sentences), its own split (four styles held out).
- CMU: pairs from scripts/build_pairs_cmu.py, subject 7 held out.

Rows: ``paper``, ``default`` and the ``retrieval`` peer (nearest neighbours on segment summaries),
and with ``--ablations`` the default with one part changed at a time. Multi-fold figures are
means over the folds weighted by their test segments. Feeds docs/accuracy.md.

    python bench/bench_accuracy.py [--data ../shared/data] [--ablations] [--only crowd]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))

import build_pairs_bandai  # noqa: E402
import build_pairs_cmu  # noqa: E402

from app.learning.describer import PRESETS  # noqa: E402
from app.motion.features import FeatureConfig  # noqa: E402
from app.training import pipeline  # noqa: E402
from app.training.dataset import PairsSegment, load_segment_features, read_pairs  # noqa: E402

STYLE_FOLDS = (
    ("angry", "old", "childish", "feminine"),
    ("happy", "sad", "proud", "tired"),
    ("active", "musical", "giant", "chimpira"),
    ("not-confident", "masculinity"),
)

DEFAULT = PRESETS["default"]
ABLATIONS = (
    PRESETS["sentence-groups"],
    DEFAULT.replace(name="default, TF-IDF sentence groups", grouping="sentences"),
    DEFAULT.replace(name="default, PCA front end", front_end="pca"),
    DEFAULT.replace(name="default, no trajectory", trajectory=False),
    DEFAULT.replace(name="default, HMMs alone", recognition="hmm"),
    DEFAULT.replace(name="default, descriptors alone", recognition="descriptor"),
    DEFAULT.replace(name="default, eq. 26 search ranking", sentences="search", n_mix_symbols=3),
    DEFAULT.replace(name="default, T fitted on 3 held-out folds", calibration_folds=3),
)

Folds = Iterator[tuple[list[int], list[int]]]


def folds_by_style(segments: list[PairsSegment]) -> Folds:
    styles = []
    for s in segments:
        match = re.match(r"dataset-1_[a-z-]+_([a-z-]+)_", s.clip)
        styles.append(match[1] if match else "")
    for held_out in STYLE_FOLDS:
        test = [i for i, style in enumerate(styles) if style in held_out]
        yield [i for i in range(len(segments)) if i not in set(test)], test


def fold_by_split_column(segments: list[PairsSegment]) -> Folds:
    test = [i for i, s in enumerate(segments) if s.split == "test"]
    yield [i for i in range(len(segments)) if i not in set(test)], test


def pooled(results: list[pipeline.EvaluationResult]) -> dict[str, float | None]:
    """Fold results as one: means weighted by each fold's test segments."""
    weights = np.array([r.report.n_segments for r in results], dtype=float)

    def mean(values: list[float | None]) -> float | None:
        if any(v is None for v in values):
            return None
        return float(np.average(np.array(values, dtype=float), weights=weights))

    reports = [r.report for r in results]
    row: dict[str, float | None] = {
        f"acc@{i + 1}": mean([rep.accuracy_at_k[i] for rep in reports]) for i in range(5)
    }
    for key in ("bleu4", "rouge_l", "symbol_accuracy", "label_accuracy", "distinct_at_k"):
        row[key] = mean([getattr(rep, key) for rep in reports])
    row["calibration_error"] = mean([rep.calibration_error for rep in reports])
    row["n_segments"] = float(weights.sum())
    row["n_symbols"] = float(np.mean([r.n_symbols for r in results]))
    return row


COLUMNS = ("acc@1", "acc@2", "acc@3", "acc@4", "acc@5", "bleu4", "rouge_l")
COLUMNS += ("symbol_accuracy", "label_accuracy", "distinct_at_k", "calibration_error")
HEADER = (
    "| data | config | test segs | symbols | acc@1 | acc@2 | acc@3 | acc@4 | acc@5 | BLEU-4 |"
    " ROUGE-L | symbol acc | label acc | distinct@5 | ECE | time |"
)


def print_row(name: str, config: str, row: dict[str, float | None], seconds: float) -> None:
    def cell(key: str) -> str:
        value = row[key]
        return "-" if value is None else f"{value:.2f}"

    symbols = "-" if not row["n_symbols"] else f"{row['n_symbols']:.0f}"
    cells = " | ".join(cell(c) for c in COLUMNS)
    print(
        f"| {name} | {config} | {row['n_segments']:.0f} | {symbols} | {cells} | {seconds:.0f} s |",
        flush=True,
    )


def evaluate(name, segments, features, folds, configs) -> None:  # type: ignore[no-untyped-def]
    """One row per config plus the retrieval peer, each over all folds."""
    per_config: dict[str, list[pipeline.EvaluationResult]] = {}
    seconds: dict[str, float] = {}
    for train, test in folds:
        for config in (*configs, None):  # None: the retrieval peer
            started = time.perf_counter()
            results = pipeline.evaluate_split(
                segments,
                features,
                train,
                test,
                [config] if config is not None else [],
                FeatureConfig(),
                k=5,
                n_jobs=2,
                with_retrieval=config is None,
            )
            for r in results:
                per_config.setdefault(r.config, []).append(r)
                seconds[r.config] = seconds.get(r.config, 0.0) + time.perf_counter() - started
    for config, results in per_config.items():
        print_row(name, config, pooled(results), seconds[config])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--ablations", action="store_true", help="default with one part changed")
    parser.add_argument("--only", choices=["simulated", "crowd", "cmu"], action="append")
    args = parser.parse_args()
    print(HEADER)
    print("|" + "---|" * 16)
    configs = (PRESETS["paper"], *(ABLATIONS if args.ablations else ()), DEFAULT)
    with tempfile.TemporaryDirectory() as tmp:
        sets = []
        for key, name, builder, clips, folds in (
            ("simulated", "Bandai-1, simulated crowd, 4 folds by style", build_pairs_bandai,
             args.data / "bandai-1", folds_by_style),
            ("crowd", "Bandai-1, real crowd (crowd-kit split)", None, args.data / "bandai-1",
             fold_by_split_column),
            ("cmu", "CMU, subject 7 held out", build_pairs_cmu, args.data / "cmu",
             fold_by_split_column),
        ):  # fmt: skip
            if args.only and key not in args.only:
                continue
            if builder is None:
                pairs = args.data / "crowd-kit" / "bandai-1-pairs.csv"
            else:
                pairs = Path(tmp) / f"{key}.csv"
                with contextlib.redirect_stdout(io.StringIO()):
                    builder.main([str(clips), "-o", str(pairs)])
            sets.append((name, pairs, clips, folds))
        for name, pairs, clips, folds in sets:
            segments = read_pairs(pairs, split_column="split")
            features = load_segment_features(segments, clips, FeatureConfig())
            evaluate(name, segments, features, list(folds(segments)), configs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
