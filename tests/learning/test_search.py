from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.learning.latent import MotionLanguageModel, count_words
from app.learning.ngram import NGramModel
from app.learning.search import (
    ScoredSentence,
    _bound_step,
    k_best_sentences,
    merge_sentences,
    rerank_candidates,
    search_k_best,
)
from app.learning.text import BOS_ID, EOS_ID, UNK_ID, Vocabulary, tokenize

N_WORDS = 9  # UNK, BOS, EOS and 6 words


def small_corpus(rng: np.random.Generator, n_words: int = N_WORDS, n_sentences: int = 25):
    return [rng.integers(3, n_words, size=rng.integers(1, 6)).tolist() for _ in range(n_sentences)]


def objective(
    raw: float, n: int, *, length_normalise=False, length_alpha=1.0, word_bonus=0.0
) -> float:
    return (raw / n**length_alpha if length_normalise else raw) + word_bonus * n


def brute_force(log_p_word, lm, k, *, max_words, min_words=0, word_weight=1.0, **length):
    scored = []
    for n in range(max(1, min_words), max_words + 1):
        for ids in itertools.product(range(3, lm.n_words_), repeat=n):
            raw = word_weight * float(log_p_word[list(ids)].sum()) + lm.score_sentence(ids)
            if raw > -np.inf:
                scored.append((objective(raw, n, **length), ids))
    scored.sort(key=lambda t: -t[0])
    return scored[:k], scored


def assert_matches_brute_force(found: list[ScoredSentence], expected, everything) -> None:
    """Same scores in the same order; same sentences up to exact ties."""
    np.testing.assert_allclose(
        [s.score for s in found], [score for score, _ in expected], rtol=1e-10
    )
    by_ids = {ids: score for score, ids in everything}
    for s in found:
        np.testing.assert_allclose(s.score, by_ids[s.ids], rtol=1e-10)
    kth = expected[-1][0]
    clearly_in = {ids for score, ids in expected if score > kth + 1e-9}
    assert clearly_in <= {s.ids for s in found}
    assert len({s.ids for s in found}) == len(found)


CONFIGS = [
    # the paper: bigram, MLE, no end token (every prefix is a sentence)
    {"order": 2, "smoothing": "mle", "end_token": False, "min_words": 0},
    {"order": 2, "smoothing": "mle", "end_token": False, "min_words": 3},
    # end token: plain, length-normalised, per-word bonus
    {"order": 3, "smoothing": "kneser_ney", "end_token": True},
    {"order": 3, "smoothing": "kneser_ney", "end_token": True, "length_normalise": True},
    {
        "order": 3,
        "smoothing": "kneser_ney",
        "end_token": True,
        "length_normalise": True,
        "length_alpha": 0.6,
        "min_words": 2,
    },
    {"order": 2, "smoothing": "witten_bell", "end_token": True, "word_bonus": 1.5},
    {
        "order": 4,
        "smoothing": "witten_bell",
        "end_token": True,
        "word_bonus": -0.5,
        "word_weight": 0.5,
    },
    {
        "order": 3,
        "smoothing": "mle",
        "end_token": True,
        "length_normalise": True,
        "word_bonus": 0.3,
    },
    {"order": 1, "smoothing": "kneser_ney", "end_token": False, "min_words": 2},
]


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: "-".join(f"{v}" for v in c.values()))
@pytest.mark.parametrize("seed", [0, 1])
def test_k_best_equals_brute_force_enumeration(config: dict, seed: int) -> None:
    print(f"random seed: {seed}")
    rng = np.random.default_rng(seed)
    config = dict(config)
    lm = NGramModel(
        config.pop("order"), smoothing=config.pop("smoothing"), end_token=config.pop("end_token")
    ).fit(small_corpus(rng), N_WORDS)
    log_p_word = np.log(rng.dirichlet(np.ones(N_WORDS)))
    result = search_k_best(log_p_word, lm, 12, max_words=4, **config)
    assert result.exact
    length = {
        key: config[key]
        for key in ("length_normalise", "length_alpha", "word_bonus")
        if key in config
    }
    expected, everything = brute_force(
        log_p_word,
        lm,
        12,
        max_words=4,
        min_words=config.get("min_words", 0),
        word_weight=config.get("word_weight", 1.0),
        **length,
    )
    assert_matches_brute_force(list(result.sentences), expected, everything)


def test_k_best_reports_word_and_sequence_terms(rng: np.random.Generator) -> None:
    lm = NGramModel(3).fit(small_corpus(rng), N_WORDS)
    log_p_word = np.log(rng.dirichlet(np.ones(N_WORDS)))
    for s in k_best_sentences(log_p_word, lm, 5, max_words=5, word_weight=0.7):
        np.testing.assert_allclose(s.log_p_words, log_p_word[list(s.ids)].sum())
        np.testing.assert_allclose(s.log_p_sequence, lm.score_sentence(s.ids))
        np.testing.assert_allclose(s.score, 0.7 * s.log_p_words + s.log_p_sequence)


def test_k_best_sentences_are_distinct_and_sorted(rng: np.random.Generator) -> None:
    lm = NGramModel(2, smoothing="mle", end_token=False).fit(small_corpus(rng), N_WORDS)
    found = k_best_sentences(np.log(rng.dirichlet(np.ones(N_WORDS))), lm, 50, max_words=6)
    assert len(found) == 50
    assert len({s.ids for s in found}) == 50
    scores = [s.score for s in found]
    assert scores == sorted(scores, reverse=True)


def test_min_words_filters_short_sentences(rng: np.random.Generator) -> None:
    lm = NGramModel(2, smoothing="mle", end_token=False).fit(small_corpus(rng), N_WORDS)
    log_p_word = np.log(rng.dirichlet(np.ones(N_WORDS)))
    unfiltered = k_best_sentences(log_p_word, lm, 5, max_words=6)
    # Without an end token every extension lowers the score: fragments win (the paper's limit).
    assert len(unfiltered[0].ids) == 1
    filtered = k_best_sentences(log_p_word, lm, 5, max_words=6, min_words=3)
    assert all(len(s.ids) >= 3 for s in filtered)
    assert all(len(s.ids) <= 6 for s in filtered)


def test_search_never_emits_unk_bos_eos_or_excluded(rng: np.random.Generator) -> None:
    sentences = [[UNK_ID, 3, 4], [UNK_ID, UNK_ID], [5, UNK_ID]] + small_corpus(rng)
    lm = NGramModel(3).fit(sentences, N_WORDS)
    log_p_word = np.full(N_WORDS, np.log(0.01))
    log_p_word[[UNK_ID, BOS_ID, EOS_ID]] = 0.0  # tempt the search with the special ids
    for normalise in (False, True):
        found = k_best_sentences(
            log_p_word, lm, 30, max_words=5, exclude=[4], length_normalise=normalise
        )
        assert len(found) == 30
        emitted = {w for s in found for w in s.ids}
        assert emitted.isdisjoint({UNK_ID, BOS_ID, EOS_ID, 4})


def test_heuristic_none_agrees_with_backoff_heuristic(rng: np.random.Generator) -> None:
    n_words = 40
    sentences = small_corpus(rng, n_words=n_words, n_sentences=200)
    for lm in (
        NGramModel(3).fit(sentences, n_words),
        NGramModel(2, smoothing="mle", end_token=False).fit(sentences, n_words),
    ):
        log_p_word = np.log(rng.dirichlet(np.full(n_words, 0.3)))
        informed = search_k_best(log_p_word, lm, 8, max_words=8, min_words=2)
        plain = search_k_best(log_p_word, lm, 8, max_words=8, min_words=2, heuristic="none")
        assert informed.exact and plain.exact
        np.testing.assert_allclose(
            [s.score for s in informed.sentences], [s.score for s in plain.sentences], rtol=1e-12
        )
        assert informed.n_expansions <= plain.n_expansions


def test_heuristic_none_rejects_objectives_that_rise_with_length(rng: np.random.Generator) -> None:
    lm = NGramModel(2).fit(small_corpus(rng), N_WORDS)
    log_p_word = np.log(rng.dirichlet(np.ones(N_WORDS)))
    with pytest.raises(ValueError, match="length_normalise"):
        search_k_best(log_p_word, lm, heuristic="none", length_normalise=True)
    with pytest.raises(ValueError, match="word_bonus"):
        search_k_best(log_p_word, lm, heuristic="none", word_bonus=1.0)
    with pytest.raises(ValueError, match="positive entries"):
        search_k_best(np.abs(log_p_word), lm, heuristic="none")


def test_budget_exhaustion_returns_distinct_sorted_inexact(rng: np.random.Generator) -> None:
    lm = NGramModel(3).fit(small_corpus(rng), N_WORDS)
    log_p_word = np.log(rng.dirichlet(np.ones(N_WORDS)))
    for normalise in (False, True):
        result = search_k_best(
            log_p_word, lm, 5, max_words=6, max_expansions=2, length_normalise=normalise
        )
        assert not result.exact
        assert 1 <= len(result.sentences) <= 5
        ids = [s.ids for s in result.sentences]
        assert len(set(ids)) == len(ids)
        scores = [s.score for s in result.sentences]
        assert scores == sorted(scores, reverse=True)
        for s in result.sentences:
            raw = s.log_p_words + lm.score_sentence(s.ids)
            np.testing.assert_allclose(
                s.score, objective(raw, len(s.ids), length_normalise=normalise)
            )


def test_search_returns_fewer_when_fewer_sentences_exist() -> None:
    lm = NGramModel(2, smoothing="mle", floor=0.0).fit([[3, 4]], 5)
    log_p_word = np.log(np.full(5, 0.2))
    found = k_best_sentences(log_p_word, lm, 10, max_words=4)
    assert [s.ids for s in found] == [(3, 4)]


def test_search_rejects_invalid_arguments(rng: np.random.Generator) -> None:
    lm = NGramModel(2).fit(small_corpus(rng), N_WORDS)
    good = np.log(np.full(N_WORDS, 1 / N_WORDS))
    with pytest.raises(ValueError, match="shape"):
        k_best_sentences(good[:-1], lm)
    with pytest.raises(ValueError, match="NaN"):
        k_best_sentences(np.full(N_WORDS, np.nan), lm)
    with pytest.raises(ValueError, match="min_words"):
        k_best_sentences(good, lm, max_words=3, min_words=4)
    with pytest.raises(ValueError, match="k must"):
        k_best_sentences(good, lm, 0)
    with pytest.raises(ValueError, match="heuristic"):
        k_best_sentences(good, lm, heuristic="greedy")
    with pytest.raises(ValueError, match="word_weight"):
        k_best_sentences(good, lm, word_weight=-1.0)
    with pytest.raises(ValueError, match="exclude"):
        k_best_sentences(good, lm, exclude=[N_WORDS])


def test_rerank_candidates_scores_like_the_search(rng: np.random.Generator) -> None:
    lm = NGramModel(3).fit(small_corpus(rng), N_WORDS)
    log_p_word = np.log(rng.dirichlet(np.ones(N_WORDS)))
    options = {"length_normalise": True, "length_alpha": 0.8, "word_weight": 1.3}
    found = k_best_sentences(log_p_word, lm, 6, max_words=5, **options)
    candidates = [list(s.ids) for s in reversed(found)] + [list(found[0].ids)]  # a duplicate
    reranked = rerank_candidates(candidates, log_p_word, lm, **options)
    assert [s.ids for s in reranked] == [s.ids for s in found]
    np.testing.assert_allclose([s.score for s in reranked], [s.score for s in found])
    np.testing.assert_allclose(
        [s.log_p_sequence for s in reranked], [s.log_p_sequence for s in found]
    )


def test_rerank_candidates_drops_impossible_and_rejects_invalid(rng: np.random.Generator) -> None:
    lm = NGramModel(2).fit(small_corpus(rng), N_WORDS)
    log_p_word = np.log(rng.dirichlet(np.ones(N_WORDS)))
    log_p_word[5] = -np.inf
    reranked = rerank_candidates([[3, 4], [5, 3], [UNK_ID, 3]], log_p_word, lm)
    assert {s.ids for s in reranked} == {(3, 4), (UNK_ID, 3)}
    with pytest.raises(ValueError, match="empty"):
        rerank_candidates([[]], log_p_word, lm)
    with pytest.raises(ValueError, match="BOS/EOS"):
        rerank_candidates([[3, EOS_ID]], log_p_word, lm)
    with pytest.raises(ValueError, match="ids must lie"):
        rerank_candidates([[N_WORDS]], log_p_word, lm)


def test_merge_sentences_keeps_best_score_per_sentence() -> None:
    a = [ScoredSentence((3,), -1.0, -0.5, -0.5), ScoredSentence((4,), -3.0, -1.0, -2.0)]
    b = [ScoredSentence((4,), -2.0, -1.0, -1.0), ScoredSentence((5,), -4.0, -2.0, -2.0)]
    merged = merge_sentences(a, b)
    assert [(s.ids, s.score) for s in merged] == [((3,), -1.0), ((4,), -2.0), ((5,), -4.0)]
    assert len(merge_sentences(a, b, k=2)) == 2


@pytest.mark.parametrize(
    ("order", "smoothing", "end_token"),
    [(3, "kneser_ney", True), (4, "witten_bell", False), (2, "mle", True)],
)
def test_bound_step_compiled_matches_numpy(
    order: int, smoothing: str, end_token: bool, rng: np.random.Generator
) -> None:
    lm = NGramModel(order, smoothing=smoothing, end_token=end_token).fit(
        small_corpus(rng, n_words=30, n_sentences=100), 30
    )
    graph = lm.backoff_graph()
    gain = np.log(rng.dirichlet(np.ones(30)))
    gain[[UNK_ID, BOS_ID, EOS_ID]] = -np.inf
    after = rng.normal(-5.0, 2.0, size=graph.n_states)
    np.testing.assert_allclose(
        _bound_step(graph, gain, after, "compiled"),
        _bound_step(graph, gain, after, "numpy"),
        rtol=1e-12,
    )


def test_bound_step_bounds_every_history_one_step_ahead(rng: np.random.Generator) -> None:
    n_words = 10
    lm = NGramModel(3, smoothing="kneser_ney").fit(small_corpus(rng, n_words=n_words), n_words)
    graph = lm.backoff_graph()
    after = rng.normal(-3.0, 1.0, size=graph.n_states)
    gain = rng.normal(-2.0, 1.0, size=n_words)
    bound = _bound_step(graph, gain, after)
    tight = 0
    for history in itertools.product(range(n_words), repeat=2):
        if BOS_ID in history[1:] or EOS_ID in history:
            continue
        log_p = lm.log_prob_next(history)
        after_w = after[lm.child_states(history)]
        true = np.max(log_p + gain + after_w)
        state = lm.context_state(history)
        assert true <= bound[state] + 1e-12
        tight += np.isclose(true, bound[state], rtol=1e-12)
    assert tight > 0


def test_describes_symbols_end_to_end() -> None:
    """text -> latent -> n-gram -> search on two symbols with their own sentences."""
    corpus = {
        0: ["A person walks forward.", "The person walks forward slowly.", "a man walks"],
        1: ["A person waves the right hand.", "someone waves a hand", "the man waves"],
    }
    tokens = {sym: [tokenize(s) for s in sents] for sym, sents in corpus.items()}
    vocab = Vocabulary.build(t for ts in tokens.values() for t in ts)
    symbols = [sym for sym, ts in tokens.items() for _ in ts]
    ids = [vocab.encode(t).tolist() for ts in tokens.values() for t in ts]
    counts = count_words(symbols, ids, n_symbols=2, n_words=len(vocab))
    language = MotionLanguageModel(2, n_iter=300, smoothing=0.01, random_state=0).fit(counts)
    lm = NGramModel(3, smoothing="kneser_ney").fit(ids, len(vocab))
    log_p = language.log_word_given_symbol()
    for symbol, verb in ((0, "walks"), (1, "waves")):
        found = k_best_sentences(log_p[symbol], lm, 3, max_words=8, length_normalise=True)
        best = vocab.decode(found[0].ids)
        assert verb in best, best
        other = "waves" if verb == "walks" else "walks"
        assert all(other not in vocab.decode(s.ids) for s in found)


@pytest.mark.parametrize("ties", [False, True])
@pytest.mark.parametrize("normalise", [False, True])
def test_k_best_equals_brute_force_beyond_first_sorted_chunk(
    ties: bool, normalise: bool, rng: np.random.Generator
) -> None:
    n_words = 33  # 30 words: more children than one sorted chunk
    if ties:  # every word once: equal unigram probabilities, equal P(w | motion)
        lm = NGramModel(1, end_token=False).fit([[w] for w in range(3, n_words)], n_words)
        log_p_word = np.full(n_words, -np.log(n_words))
    else:
        lm = NGramModel(2).fit(small_corpus(rng, n_words=n_words, n_sentences=80), n_words)
        log_p_word = np.log(rng.dirichlet(np.ones(n_words)))
    found = k_best_sentences(log_p_word, lm, 80, max_words=2, length_normalise=normalise)
    expected, everything = brute_force(log_p_word, lm, 80, max_words=2, length_normalise=normalise)
    assert_matches_brute_force(found, expected, everything)
