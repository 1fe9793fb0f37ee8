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

from app.learning.describer_config import PRESETS  # noqa: E402
from app.learning.evaluation import EvaluationReport  # noqa: E402
from app.motion.features import FeatureConfig  # noqa: E402
from app.training import evaluating  # noqa: E402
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
    DEFAULT.replace(name="default, raw evidence (no calibration)", probability_folds=0),
    DEFAULT.replace(name="default, 3 calibration folds", probability_folds=3),
    DEFAULT.replace(name="default, moderated motion tests (prior df 4)", split_prior_df=4.0),
    DEFAULT.replace(name="default, MiniRocket third expert", rocket_expert=True),
    DEFAULT.replace(name="default, no within-symbol neighbours", within_symbol_neighbours=False),
    DEFAULT.replace(name="default, closeness calibrated", calibration_closeness=True),
    DEFAULT.replace(name="default, ranked by meaning", rank_by_wording=False),
    DEFAULT.replace(name="default, no nearest segments vote", anywhere_vote=False),
)

Folds = Iterator[tuple[list[int], list[int]]]


def style_of(clip: str) -> str:
    """Bandai-1 file names give action and style; a style is one recording session."""
    match = re.match(r"dataset-1_[a-z-]+_([a-z-]+)_", clip)
    return match[1] if match else ""


def folds_by_style(segments: list[PairsSegment]) -> Folds:
    styles = [style_of(s.clip) for s in segments]
    for held_out in STYLE_FOLDS:
        test = [i for i, style in enumerate(styles) if style in held_out]
        yield [i for i in range(len(segments)) if i not in set(test)], test


def fold_by_split_column(segments: list[PairsSegment]) -> Folds:
    test = [i for i, s in enumerate(segments) if s.split == "test"]
    yield [i for i in range(len(segments)) if i not in set(test)], test


SMALL_CROWD_CLIPS = 30
SMALL_CROWD_SENTENCES = 2
SMALL_CROWD_DRAWS = 3


def small_crowd(segments: list[PairsSegment]) -> tuple[list[PairsSegment], Folds]:
    """A small crowd: 30 training clips of 2 sentences each (three random draws), tested on the
    published split with all its sentences. Returns the segments (trimmed copies for training)
    and one fold per draw."""
    test = [s for s in segments if s.split == "test"]
    train_pool = [s for s in segments if s.split != "test"]
    trimmed: list[PairsSegment] = list(test)
    folds = []
    for draw in range(SMALL_CROWD_DRAWS):
        rng = np.random.default_rng(draw)
        chosen = rng.choice(len(train_pool), SMALL_CROWD_CLIPS, replace=False)
        train = []
        for j in sorted(chosen.tolist()):
            s = train_pool[j]
            keep = sorted(rng.choice(len(s.sentences), SMALL_CROWD_SENTENCES, replace=False))
            copy = PairsSegment(s.clip, s.start_s, s.end_s, split=s.split, label=s.label)
            for k in keep:
                copy.add(s.sentences[k], s.annotators[k] if s.annotators else "")
            train.append(len(trimmed))
            trimmed.append(copy)
        folds.append((train, list(range(len(test)))))
    return trimmed, iter(folds)


def pooled(results: list[evaluating.EvaluationResult]) -> dict[str, float | None]:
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
    # Calibration pools the shown probabilities themselves, not the folds' errors.
    row["calibration_error"] = pooled_calibration(reports, top_only=True)
    row["calibration_error_top_k"] = pooled_calibration(reports, top_only=False)
    row["brier_top_k"] = mean([rep.brier_top_k for rep in reports])
    for key in ("not_sure_wrong", "not_sure_right"):
        row[key] = mean_present([getattr(rep, key) for rep in reports], reports, key)
    row["n_segments"] = float(weights.sum())
    row["n_symbols"] = float(np.mean([r.n_symbols for r in results]))
    return row


def pooled_calibration(reports: list[EvaluationReport], *, top_only: bool) -> float | None:
    """ECE of all folds' shown probabilities together, from their reliability bins (a bin's
    |hits - probability mass| summed, over all shown sentences: one ECE over the union)."""
    bins_of = [rep.reliability_top if top_only else rep.reliability_top_k for rep in reports]
    if any(not bins for bins in bins_of):
        return None
    n = np.zeros(10)
    hits = np.zeros(10)
    mass = np.zeros(10)
    for bins in bins_of:
        for b in bins:
            i = round(b.low * 10)
            n[i] += b.n
            hits[i] += b.accuracy * b.n
            mass[i] += b.mean_probability * b.n
    return float(np.sum(np.abs(hits - mass)) / n.sum())


def mean_present(
    values: list[float | None], reports: list[EvaluationReport], key: str
) -> float | None:
    """A rate averaged over the folds that have a denominator for it (wrong or right tops)."""
    pairs = []
    for value, rep in zip(values, reports, strict=True):
        if value is None or rep.label_accuracy is None:
            continue
        share = rep.label_accuracy if key == "not_sure_right" else 1.0 - rep.label_accuracy
        pairs.append((value, share * rep.n_segments))
    if not pairs:
        return None
    return float(np.average([v for v, _ in pairs], weights=[w for _, w in pairs]))


COLUMNS = ("acc@1", "acc@2", "acc@3", "acc@4", "acc@5", "bleu4", "rouge_l")
COLUMNS += ("symbol_accuracy", "label_accuracy", "distinct_at_k", "calibration_error")
COLUMNS += ("calibration_error_top_k", "brier_top_k", "not_sure_wrong", "not_sure_right")
HEADER = (
    "| data | config | test segs | symbols | acc@1 | acc@2 | acc@3 | acc@4 | acc@5 | BLEU-4 |"
    " ROUGE-L | symbol acc | label acc | distinct@5 | ECE | ECE@5 | Brier@5 | not sure: wrong |"
    " not sure: right | time |"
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


def evaluate(name, segments, features, folds, configs, fold_names=(), peer=True) -> None:  # type: ignore[no-untyped-def]
    """One row per config plus the retrieval peer, pooled over all folds, then (with more
    than one fold) one row per fold for each."""
    per_config: dict[str, list[evaluating.EvaluationResult]] = {}
    seconds: dict[str, float] = {}
    for train, test in folds:
        for config in (*configs, *([None] if peer else [])):  # None: the retrieval peer
            started = time.perf_counter()
            results = evaluating.evaluate_split(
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
    if len(folds) > 1:
        for f in range(len(folds)):
            label = fold_names[f] if f < len(fold_names) else f"fold {f + 1}"
            for config, results in per_config.items():
                print_row(f"{name}: {label}", config, pooled([results[f]]), 0.0)


def sessions_of(segments: list[PairsSegment]) -> list[str]:
    """The recording session of each segment, for held-out folds inside training: the
    ``session`` column where the pairs file has one, else the clip."""
    return [s.session or s.clip for s in segments]


DATA_SETS = ("simulated", "crowd", "crowd-folds", "small", "cmu")


def data_sets(
    data: Path, tmp: Path, only: list[str] | None = None
) -> Iterator[
    tuple[str, list[PairsSegment], list[np.ndarray], list[tuple[list[int], list[int]]], list[str]]
]:
    """(name, segments, features, folds, fold names) of each shared data set (``only``: these
    keys of ``DATA_SETS``); the simulated and CMU pairs files are built in ``tmp``."""
    style_names = [", ".join(fold) for fold in STYLE_FOLDS]
    crowd_pairs = data / "crowd-kit" / "bandai-1-pairs.csv"
    bandai = data / "bandai-1"
    sets = []
    for key, name, builder, clips, folds, names in (
        ("simulated", "Bandai-1, simulated crowd, 4 folds by style", build_pairs_bandai,
         bandai, folds_by_style, style_names),
        ("crowd", "Bandai-1, real crowd (crowd-kit split)", None, bandai,
         fold_by_split_column, []),
        ("crowd-folds", "Bandai-1, real crowd, 4 folds by style", None, bandai,
         folds_by_style, style_names),
        ("small", f"Bandai-1, small real crowd ({SMALL_CROWD_CLIPS} clips x "
         f"{SMALL_CROWD_SENTENCES} sentences, 3 draws)", None, bandai, None,
         [f"draw {d + 1}" for d in range(SMALL_CROWD_DRAWS)]),
        ("cmu", "CMU, subject 7 held out", build_pairs_cmu, data / "cmu",
         fold_by_split_column, []),
    ):  # fmt: skip
        if only and key not in only:
            continue
        if builder is None:
            pairs = crowd_pairs
        else:
            pairs = tmp / f"{key}.csv"
            with contextlib.redirect_stdout(io.StringIO()):
                builder.main([str(clips), "-o", str(pairs)])
        sets.append((name, pairs, clips, folds, names))
    for name, pairs, clips, folds, names in sets:
        segments = read_pairs(pairs, split_column="split")
        if folds is None:
            segments, fold_list = small_crowd(segments)
        else:
            fold_list = folds(segments)
        yield (
            name,
            segments,
            load_segment_features(segments, clips, FeatureConfig()),
            list(fold_list),
            names,
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--ablations", action="store_true", help="default with one part changed")
    parser.add_argument(
        "--ablation",
        action="append",
        metavar="TEXT",
        help="only the ablations whose name contains TEXT (implies --ablations)",
    )
    parser.add_argument(
        "--no-sessions", action="store_true", help="leave out the 'sessions given' rows"
    )
    parser.add_argument("--only", choices=DATA_SETS, action="append")
    args = parser.parse_args()
    print(HEADER)
    print("|" + "---|" * 20)
    ablations = list(ABLATIONS) if args.ablations else []
    if args.ablation:
        ablations = [a for a in ABLATIONS if any(t in a.name for t in args.ablation)]
    configs = (PRESETS["paper"], *ablations, DEFAULT)
    with tempfile.TemporaryDirectory() as tmp:
        for name, segments, features, fold_list, names in data_sets(
            args.data, Path(tmp), args.only
        ):
            evaluate(name, segments, features, fold_list, configs, names)
            if "Bandai-1" in name and not args.no_sessions:
                # The same with the recording sessions (styles) given, as a pairs file's
                # ``session`` column would: the calibration's folds then hold out whole sessions.
                for s in segments:
                    s.session = style_of(s.clip)
                evaluate(f"{name}, sessions given", segments, features, fold_list, (DEFAULT,),
                         names, peer=False)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
