"""Benchmark the k-best sentence search (app/learning/search.py) on a 5,000-word vocabulary.

A trigram Kneser-Ney model is trained on 20,000 sentences drawn from a Zipfian template grammar
(fixed seed); each query is a random peaked log P(w | motion) (most mass on a few dozen words of
one "motion topic"); k = 5. Reported: p50/p90 milliseconds over the queries, per configuration,
against baselines run on the same queries:

- "dijkstra, no heuristic": the same search with heuristic="none" (plain Dijkstra);
- "naive dijkstra": a textbook Dijkstra that pushes every child of every popped prefix and
  recomputes each language-model vector (no caching, no lazy children, no bound), capped at
  ``--naive-cap`` expansions per query (capped runs are counted at the time they took).

Run:  .venv/bin/python bench/bench_search.py [--queries 50] [--markdown docs/performance.md]
"""

from __future__ import annotations

import argparse
import heapq
import platform
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from app.learning.ngram import NGramModel
from app.learning.search import SearchResult, search_k_best
from app.learning.text import BOS_ID, EOS_ID, UNK_ID

N_WORDS = 5000
N_SENTENCES = 20_000
SEED = 20150623

# Word classes of the template grammar and their sizes (sum = N_WORDS - 3 specials).
CLASSES = {
    "det": 12,
    "subj": 300,
    "verb": 1400,
    "adv": 700,
    "prep": 45,
    "noun": 1600,
    "adj": 900,
    "conj": 10,
    "part": 30,
}
TEMPLATES = [
    ("det", "subj", "verb"),
    ("det", "subj", "verb", "adv"),
    ("det", "subj", "verb", "prep", "det", "noun"),
    ("det", "adj", "subj", "verb", "adv"),
    ("det", "subj", "verb", "det", "adj", "noun"),
    ("det", "subj", "verb", "part", "conj", "verb", "adv"),
    ("det", "subj", "verb", "adv", "prep", "det", "adj", "noun"),
    ("det", "subj", "verb", "det", "noun", "conj", "verb", "part", "adv"),
    (
        "det",
        "subj",
        "part",
        "verb",
        "prep",
        "det",
        "noun",
        "conj",
        "verb",
        "adv",
        "prep",
        "det",
        "noun",
    ),
]
TEMPLATE_P = np.array([8, 10, 9, 6, 6, 4, 4, 2, 1], dtype=float)


def make_corpus(rng: np.random.Generator) -> tuple[list[list[int]], dict[str, np.ndarray]]:
    """Zipfian template sentences over ids 3..N_WORDS-1, and the ids of each word class."""
    ids = rng.permutation(np.arange(3, N_WORDS))
    classes, start = {}, 0
    for name, size in CLASSES.items():
        classes[name] = ids[start : start + size]
        start += size
    zipf = {name: (1.0 / np.arange(1, len(c) + 1) ** 1.1) for name, c in classes.items()}
    zipf = {name: p / p.sum() for name, p in zipf.items()}
    templates = rng.choice(len(TEMPLATES), size=N_SENTENCES, p=TEMPLATE_P / TEMPLATE_P.sum())
    sentences = []
    for t in templates:
        sentences.append(
            [int(classes[c][rng.choice(len(classes[c]), p=zipf[c])]) for c in TEMPLATES[t]]
        )
    return sentences, classes


def peaked_log_p_word(rng: np.random.Generator, classes: dict[str, np.ndarray]) -> np.ndarray:
    """A motion's log P(w | motion): 90% on ~40 topic words (biased to frequent ones)."""
    topic = np.concatenate(
        [
            rng.choice(classes["det"][:4], 2, replace=False),
            rng.choice(classes["subj"][:30], 3, replace=False),
            rng.choice(classes["verb"][:200], 12, replace=False),
            rng.choice(classes["adv"][:100], 8, replace=False),
            rng.choice(classes["prep"][:10], 3, replace=False),
            rng.choice(classes["noun"][:200], 8, replace=False),
            rng.choice(classes["adj"][:100], 4, replace=False),
        ]
    )
    p = np.full(N_WORDS, 0.1 / (N_WORDS - 3))
    p[topic] += 0.9 * rng.dirichlet(np.full(len(topic), 0.5))
    p[[UNK_ID, BOS_ID, EOS_ID]] = 0.0
    p /= p.sum()
    with np.errstate(divide="ignore"):
        return np.log(p)


def naive_dijkstra(
    log_p_word: np.ndarray, lm: NGramModel, k: int, max_words: int, min_words: int, cap: int
) -> list[tuple[float, tuple[int, ...]]]:
    """Textbook best-first search: push every child, recompute LM vectors, no bound."""
    emit = np.ones(lm.n_words_, dtype=bool)
    emit[[UNK_ID, BOS_ID, EOS_ID]] = False
    words = np.flatnonzero(emit)
    heap: list[tuple[float, int, tuple[int, ...], bool]] = [(0.0, 0, (), False)]
    counter, found, expansions = 1, [], 0
    while heap and len(found) < k and expansions < cap:
        neg, _, ids, done = heapq.heappop(heap)
        if done:
            found.append((-neg, ids))
            continue
        if not lm.end_token and len(ids) >= max(1, min_words):
            found.append((-neg, ids))
            if len(found) == k:
                break
        expansions += 1
        lm.clear_cache()
        lm_vec = lm.log_prob_next(ids)
        if lm.end_token and len(ids) >= max(1, min_words):
            heapq.heappush(heap, (neg - lm_vec[EOS_ID], counter, ids, True))
            counter += 1
        if len(ids) < max_words:
            scores = neg - (log_p_word[words] + lm_vec[words])
            for w, s in zip(words.tolist(), scores.tolist(), strict=True):
                heapq.heappush(heap, (s, counter, ids + (w,), False))
                counter += 1
    return found


def time_queries(fn: Callable[[np.ndarray], object], queries: list[np.ndarray]) -> np.ndarray:
    """Milliseconds of fn(query) for each query."""
    out = np.empty(len(queries))
    for i, query in enumerate(queries):
        t0 = time.perf_counter()
        fn(query)
        out[i] = (time.perf_counter() - t0) * 1e3
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=50)
    parser.add_argument("--naive-queries", type=int, default=10)
    parser.add_argument("--naive-cap", type=int, default=200)
    parser.add_argument(
        "--markdown",
        type=Path,
        default=None,
        help="append the results as a section to this markdown file",
    )
    args = parser.parse_args()

    rng = np.random.default_rng(SEED)
    t0 = time.perf_counter()
    sentences, classes = make_corpus(rng)
    t_corpus = time.perf_counter() - t0
    t0 = time.perf_counter()
    trigram = NGramModel(3, smoothing="kneser_ney", end_token=True).fit(sentences, N_WORDS)
    t_fit = time.perf_counter() - t0
    bigram_paper = NGramModel(2, smoothing="mle", end_token=False).fit(sentences, N_WORDS)
    queries = [peaked_log_p_word(rng, classes) for _ in range(args.queries)]
    n_tokens = sum(len(s) for s in sentences)
    t0 = time.perf_counter()
    search_k_best(queries[0], trigram, 5)  # builds the backoff graph, loads/compiles the kernel
    t_first = time.perf_counter() - t0
    print(
        f"corpus: {N_SENTENCES} sentences, {n_tokens} tokens, "
        f"{len(np.unique(np.concatenate(sentences)))} distinct words of {N_WORDS} "
        f"({t_corpus:.1f} s); trigram KN fit {t_fit * 1e3:.0f} ms; "
        f"n-grams {[len(c) for c in trigram.counts_]}; first search (graph + kernel load) "
        f"{t_first * 1e3:.0f} ms"
    )

    configs: list[tuple[str, NGramModel, dict[str, Any]]] = [
        ("trigram KN + EOS, plain", trigram, {}),
        ("trigram KN + EOS, /n (alpha=1)", trigram, {"length_normalise": True}),
        ("trigram KN + EOS, bonus 2/word", trigram, {"word_bonus": 2.0}),
        ("paper: bigram MLE, no EOS, min 3", bigram_paper, {"min_words": 3}),
    ]
    rows = []
    for name, lm, kw in configs:
        search_k_best(queries[0], lm, 5, **kw)  # warm the graph of this model
        for heuristic in ("backoff", "none"):
            if heuristic == "none" and (kw.get("length_normalise") or kw.get("word_bonus")):
                continue
            results: list[SearchResult] = []
            lm.clear_cache()
            ms = time_queries(
                lambda q, lm=lm, kw=kw, h=heuristic, out=results: out.append(
                    search_k_best(q, lm, 5, max_words=20, heuristic=h, **kw)
                ),
                queries,
            )
            label = "A* (backoff bound)" if heuristic == "backoff" else "dijkstra, no heuristic"
            rows.append(
                (
                    name,
                    label,
                    np.percentile(ms, 50),
                    np.percentile(ms, 90),
                    f"{np.median([r.n_expansions for r in results]):.0f}",
                    f"{sum(r.exact for r in results)}/{len(results)}",
                    f"{np.mean([len(r.sentences[0].ids) for r in results]):.1f}",
                )
            )
        if not kw.get("length_normalise") and not kw.get("word_bonus"):
            min_words = int(kw.get("min_words", 0))
            ms = time_queries(
                lambda q, lm=lm, mw=min_words: naive_dijkstra(q, lm, 5, 20, mw, args.naive_cap),
                queries[: args.naive_queries],
            )
            rows.append(
                (
                    name,
                    f"naive dijkstra (cap {args.naive_cap} exp.)",
                    np.percentile(ms, 50),
                    np.percentile(ms, 90),
                    "-",
                    "-",
                    "-",
                )
            )

    lines = [
        "| configuration | search | p50 ms | p90 ms | p50 ratio | median expansions "
        "| exact | words in best |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    reference: dict[str, float] = {}
    for name, label, p50, p90, expansions, exact, words in rows:
        reference.setdefault(name, p50)  # the A* row comes first
        lines.append(
            f"| {name} | {label} | {p50:.2f} | {p90:.2f} | {p50 / reference[name]:.1f}x "
            f"| {expansions} | {exact} | {words} |"
        )
    table = "\n".join(lines)
    print(table)

    if args.markdown is not None:
        intro = (
            f"`bench/bench_search.py` (seed {SEED}): a {N_WORDS}-word vocabulary, "
            f"{N_SENTENCES} Zipfian template sentences ({n_tokens} tokens), a trigram "
            "Kneser-Ney model with EOS (and the paper's bigram MLE without EOS), "
            f"{args.queries} random peaked log P(w | motion), k = 5, max_words = 20; "
            f"{platform.machine()}, Python {platform.python_version()}, one thread, on a "
            "machine shared with other jobs. Ratio = p50 / p50 of the A* search in the same "
            'configuration. "exact" counts queries that finished within the expansion '
            "budget (their top 5 is provably exact). The naive baseline (push every child, "
            f"recompute every LM vector) is capped at {args.naive_cap} expansions and run on "
            f"{args.naive_queries} queries, so its times are lower bounds. The first search on "
            f"a model builds its backoff graph and loads the compiled kernel: {t_first * 1e3:.0f} "
            "ms here."
        )
        section = ["", "## k-best search", "", textwrap.fill(intro, width=100), "", table, ""]
        with args.markdown.open("a", encoding="utf-8") as fh:
            fh.write("\n".join(section))
        print(f"appended to {args.markdown}")


if __name__ == "__main__":
    main()
