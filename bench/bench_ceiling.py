"""How far sentence choice alone can go: the learner's own sentence ranking given each test
segment's true action (a perfect recogniser), on the shared data sets with labels.

Every training segment's symbol is its label (labels are for scoring only everywhere else),
and each test segment is described from its own label's crowd alone, ranked as
``MeaningTable.rank`` ranks them: by meaning (``rank_by_wording=False``) and by whole sentence
(the default). The rows bound what any recogniser can reach with that ranking: a test segment
whose references the crowd's most common sentences for its action do not contain cannot be
matched at acc@k. Folds and scoring as bench_accuracy.py (acc@k exact after normalisation;
label acc by its rule). Feeds docs/accuracy.md.

    python bench/bench_ceiling.py [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))
sys.path.insert(0, str(REPO / "bench"))

import build_pairs_bandai  # noqa: E402
from bench_accuracy import STYLE_FOLDS, fold_by_split_column, folds_by_style, small_crowd  # noqa: E402

from app.learning.evaluation import LabelIndex  # noqa: E402
from app.learning.meanings import MeaningTable, phrase_tables  # noqa: E402
from app.learning.phrasing import learn_subject_phrases, meaning_key, split_subject  # noqa: E402
from app.learning.text import Vocabulary, normalise_sentence, tokenize  # noqa: E402
from app.training.dataset import PairsSegment, read_pairs  # noqa: E402

K = 5


def ceiling(
    segments: list[PairsSegment], train: list[int], test: list[int], by_wording: bool
) -> tuple[list[float], float, int]:
    """(acc@1..K, label acc, test segments) of describing each test segment from its label's
    training crowd alone."""
    train_segments = [segments[i] for i in train]
    labels = sorted({str(s.label) for s in train_segments})
    symbol_of = {label: n for n, label in enumerate(labels)}
    tokens = [[tokenize(t) for t in s.sentences] for s in train_segments]
    subjects = learn_subject_phrases(t for sentences in tokens for t in sentences)
    vocabulary = Vocabulary.build(t for sentences in tokens for t in sentences)

    def ids(words: tuple[str, ...]) -> tuple[int, ...]:
        return tuple(int(i) for i in vocabulary.encode(words))

    said = []
    for sentences in tokens:
        pairs = []
        for t in sentences:
            subject, rest = split_subject(t, subjects)
            pairs.append((ids(subject), ids(rest)))
        said.append(pairs)

    def meaning_of(rest: tuple[int, ...]) -> tuple[str, ...]:
        return meaning_key(vocabulary.decode(rest))

    table = MeaningTable(
        phrase_tables(
            said, [symbol_of[str(s.label)] for s in train_segments], len(labels), meaning_of
        ),
        meaning_of,
    )

    def meaning(text: str) -> tuple[str, ...]:
        return meaning_key(split_subject(tokenize(text), subjects)[1])

    index = LabelIndex(
        [meaning(t) for s in train_segments for t in s.sentences],
        [str(s.label) for s in train_segments for _ in s.sentences],
    )
    hits = np.zeros(K)
    right = 0
    scored = 0
    for i in test:
        label = str(segments[i].label)
        if label not in symbol_of:
            continue  # no training segment of this action: no ranking to bound
        scored += 1
        posterior = np.zeros(len(labels))
        posterior[symbol_of[label]] = 1.0
        ranked = table.rank(posterior, K, 1, by_wording=by_wording)
        written = [
            " ".join([*vocabulary.decode(p.subject), *vocabulary.decode(p.rest)]) for _, p in ranked
        ]
        references = {normalise_sentence(t) for t in segments[i].sentences}
        first_hit = next(
            (r for r, text in enumerate(written) if normalise_sentence(text) in references), K
        )
        hits[first_hit:] += 1
        right += bool(written) and index.label_of(meaning(written[0])) == label
    return (hits / max(scored, 1)).tolist(), right / max(scored, 1), scored


def sentence_ceiling(
    segments: list[PairsSegment], train: list[int], test: list[int]
) -> tuple[list[float], int]:
    """(acc@1..K, test segments) of answering each test segment with its label's K most common
    training sentences, word for word after normalisation, several of one meaning allowed: no
    one-per-meaning rule, what any list of the crowd's own sentences can reach."""
    said: dict[str, Counter[str]] = {}
    for i in train:
        said.setdefault(str(segments[i].label), Counter()).update(
            normalise_sentence(t) for t in segments[i].sentences
        )
    hits = np.zeros(K)
    scored = 0
    for i in test:
        label = str(segments[i].label)
        if label not in said:
            continue
        scored += 1
        references = {normalise_sentence(t) for t in segments[i].sentences}
        written = [text for text, _ in said[label].most_common(K)]
        first_hit = next((r for r, text in enumerate(written) if text in references), K)
        hits[first_hit:] += 1
    return (hits / max(scored, 1)).tolist(), scored


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    args = parser.parse_args()
    crowd = read_pairs(args.data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
    small, draws = small_crowd(crowd)
    with tempfile.TemporaryDirectory() as tmp:
        simulated_pairs = Path(tmp) / "simulated.csv"
        with contextlib.redirect_stdout(io.StringIO()):
            build_pairs_bandai.main([str(args.data / "bandai-1"), "-o", str(simulated_pairs)])
        simulated = read_pairs(simulated_pairs, split_column="split")
    sets = [
        ("Bandai-1, simulated crowd, 4 folds by style", simulated, list(folds_by_style(simulated))),
        ("Bandai-1, real crowd (crowd-kit split)", crowd, list(fold_by_split_column(crowd))),
        ("Bandai-1, real crowd, 4 folds by style", crowd, list(folds_by_style(crowd))),
        ("Bandai-1, small real crowd (30 clips x 2 sentences, 3 draws)", small, list(draws)),
    ]
    assert len(STYLE_FOLDS) == 4
    print("| data | ranking (true action given) | test segs | "
          + " | ".join(f"acc@{k}" for k in range(1, K + 1)) + " | label acc |")  # fmt: skip
    print("|" + "---|" * (K + 4))
    for name, segments, folds in sets:
        for by_wording, ranking in ((False, "by meaning"), (True, "by whole sentence")):
            pooled_hits = np.zeros(K)
            pooled_right = 0.0
            n = 0
            for train, test in folds:
                hits, right, scored = ceiling(segments, train, test, by_wording)
                pooled_hits += np.asarray(hits) * scored
                pooled_right += right * scored
                n += scored
            cells = " | ".join(f"{h / n:.2f}" for h in pooled_hits)
            print(f"| {name} | {ranking} | {n} | {cells} | {pooled_right / n:.2f} |")
        pooled_hits, n = np.zeros(K), 0
        for train, test in folds:
            hits, scored = sentence_ceiling(segments, train, test)
            pooled_hits += np.asarray(hits) * scored
            n += scored
        cells = " | ".join(f"{h / n:.2f}" for h in pooled_hits)
        print(
            f"| {name} | the action's 5 most common sentences, several of one meaning | {n} "
            f"| {cells} | - |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
