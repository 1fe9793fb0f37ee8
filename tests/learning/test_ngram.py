from __future__ import annotations

import io
import itertools
from collections import Counter, defaultdict
from fractions import Fraction

import numpy as np
import pytest

from app.learning.ngram import SMOOTHINGS, NGramModel
from app.learning.text import BOS_ID, EOS_ID, UNK_ID

A, B, C, D = 3, 4, 5, 6  # word ids after UNK, BOS, EOS
N_WORDS = 7


def random_corpus(rng: np.random.Generator, n_sentences: int = 40, n_words: int = 12):
    return [rng.integers(3, n_words, size=rng.integers(1, 7)).tolist() for _ in range(n_sentences)]


def contexts_to_check(rng: np.random.Generator, sentences, n_words: int):
    seen = [s[:i] for s in sentences[:5] for i in range(len(s) + 1)]
    unseen = [[UNK_ID], [n_words - 1, n_words - 1, n_words - 1], [EOS_ID], [A, UNK_ID, B]]
    random = [rng.integers(0, n_words, size=rng.integers(0, 4)).tolist() for _ in range(10)]
    return seen + unseen + random


@pytest.mark.parametrize("smoothing", sorted(SMOOTHINGS))
@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("end_token", [True, False])
def test_log_prob_next_sums_to_one(
    smoothing: str, order: int, end_token: bool, rng: np.random.Generator
) -> None:
    sentences = random_corpus(rng)
    for discount in (0.75, None):
        lm = NGramModel(order, smoothing=smoothing, discount=discount, end_token=end_token).fit(
            sentences, 12
        )
        for context in contexts_to_check(rng, sentences, 12):
            log_p = lm.log_prob_next(context)
            assert log_p.shape == (12,)
            np.testing.assert_allclose(np.exp(log_p).sum(), 1.0, rtol=1e-12)
            assert log_p[BOS_ID] == -np.inf
            assert (log_p[EOS_ID] > -np.inf) == end_token
            assert np.all(log_p[[UNK_ID, *range(3, 12)]] > -np.inf)


@pytest.mark.parametrize("smoothing", sorted(SMOOTHINGS))
def test_log_prob_matches_log_prob_next(smoothing: str, rng: np.random.Generator) -> None:
    sentences = random_corpus(rng)
    lm = NGramModel(3, smoothing=smoothing).fit(sentences, 12)
    for context in contexts_to_check(rng, sentences, 12):
        lm.clear_cache()
        scalar = [lm.log_prob(w, context) for w in range(12)]  # uncached path
        np.testing.assert_allclose(scalar, lm.log_prob_next(context), rtol=1e-12)


def test_bigram_mle_matches_hand_counts() -> None:
    # BOS a b EOS / BOS a c EOS / BOS b EOS
    lm = NGramModel(2, smoothing="mle", end_token=True, floor=0.0).fit(
        [[A, B], [A, C], [B]], N_WORDS
    )
    np.testing.assert_allclose(
        np.exp(lm.log_prob_next([])), [0, 0, 0, 2 / 3, 1 / 3, 0, 0], atol=1e-15
    )
    np.testing.assert_allclose(
        np.exp(lm.log_prob_next([A])), [0, 0, 0, 0, 1 / 2, 1 / 2, 0], atol=1e-15
    )
    np.testing.assert_allclose(np.exp(lm.log_prob_next([A, B])), [0, 0, 1, 0, 0, 0, 0], atol=1e-15)
    # D never seen as a context: its distribution is the unigram one, 9 tokens in all.
    np.testing.assert_allclose(
        np.exp(lm.log_prob_next([D])), [0, 0, 3 / 8, 2 / 8, 2 / 8, 1 / 8, 0], atol=1e-15
    )
    np.testing.assert_allclose(lm.score_sentence([A, C]), np.log(2 / 3 * 1 / 2 * 1))


def test_paper_configuration_reproduces_start_and_transition_probabilities(
    rng: np.random.Generator,
) -> None:
    sentences = random_corpus(rng, n_sentences=60)
    lm = NGramModel(2, smoothing="mle", end_token=False).fit(sentences, 12)
    first = Counter(s[0] for s in sentences)
    transitions: dict[int, Counter[int]] = defaultdict(Counter)
    for s in sentences:
        for v, w in itertools.pairwise(s):
            transitions[v][w] += 1
    start = np.exp(lm.log_prob_next([]))
    for w in range(3, 12):
        np.testing.assert_allclose(start[w], first[w] / len(sentences), rtol=1e-4, atol=1e-6)
    for v, successors in transitions.items():
        p = np.exp(lm.log_prob_next([v]))
        total = sum(successors.values())
        for w in range(3, 12):
            np.testing.assert_allclose(p[w], successors[w] / total, rtol=1e-4, atol=1e-6)
    assert lm.log_prob(EOS_ID, [A]) == -np.inf
    # No end: a sentence's probability is its start and transitions only.
    s = sentences[0]
    expected = np.log(first[s[0]] / len(sentences)) + sum(
        np.log(transitions[v][w] / sum(transitions[v].values())) for v, w in itertools.pairwise(s)
    )
    np.testing.assert_allclose(lm.score_sentence(s), expected, rtol=1e-5)


def test_kneser_ney_bigram_matches_hand_computed_values() -> None:
    # BOS a b EOS / BOS b b EOS / BOS a EOS, D = 1/2, T = {UNK, EOS, a, b}
    lm = NGramModel(2, smoothing="kneser_ney", discount=0.5).fit([[A, B], [B, B], [A]], 5)
    # Continuation counts: a <- {BOS}, b <- {a, BOS, b}, EOS <- {a, b}: 1, 3, 2 of 6.
    # P1 = max(N - D, 0) / 6 + (D * 3 / 6) / 4.
    p1 = [Fraction(3, 48), 0, Fraction(15, 48), Fraction(7, 48), Fraction(23, 48)]
    np.testing.assert_allclose(np.exp(lm.log_prob_next([UNK_ID])), [float(x) for x in p1])
    # After BOS: a 2, b 1 of 3; gamma = D * 2 / 3.
    p_bos = [Fraction(3, 144), 0, Fraction(15, 144), Fraction(79, 144), Fraction(47, 144)]
    np.testing.assert_allclose(np.exp(lm.log_prob_next([])), [float(x) for x in p_bos])
    # After a: b 1, EOS 1 of 2; gamma = 1/2.
    p_a = [Fraction(3, 96), 0, Fraction(39, 96), Fraction(7, 96), Fraction(47, 96)]
    np.testing.assert_allclose(np.exp(lm.log_prob_next([A])), [float(x) for x in p_a])


def test_witten_bell_bigram_matches_hand_computed_values() -> None:
    lm = NGramModel(2, smoothing="witten_bell").fit([[A, B], [B, B], [A]], 5)
    # Unigram: counts UNK 0, EOS 3, a 2, b 3 (N = 8, 3 types): (c + 3/4) / 11.
    p1 = np.array([0.75, 0, 3.75, 2.75, 3.75]) / 11
    np.testing.assert_allclose(np.exp(lm.log_prob_next([UNK_ID])), p1)
    # After BOS: a 2, b 1 (N = 3, 2 types): (c + 2 P1) / 5.
    np.testing.assert_allclose(
        np.exp(lm.log_prob_next([])), (np.array([0, 0, 0, 2, 1]) + 2 * p1) / 5
    )


def reference_kneser_ney(sentences, n_words: int, discount: float):
    """Interpolated trigram KN written out with dictionaries (raw counts for BOS n-grams)."""
    grams = [Counter(), Counter(), Counter()]
    for s in sentences:
        seq = [BOS_ID, BOS_ID, *s, EOS_ID]
        for i in range(2, len(seq)):
            for m in (1, 2, 3):
                grams[m - 1][tuple(seq[i - m + 1 : i + 1])] += 1
    left = [Counter(), Counter()]
    for m in (2, 3):
        for gram in grams[m - 1]:
            left[m - 2][gram[1:]] += 1
    used = [
        Counter({g: (c if g[0] == BOS_ID else left[0][g]) for g, c in grams[0].items()}),
        Counter({g: (c if g[0] == BOS_ID else left[1][g]) for g, c in grams[1].items()}),
        grams[2],
    ]
    targets = [w for w in range(n_words) if w != BOS_ID]

    def prob(word, ctx):
        if not ctx:
            total = sum(used[0].values())
            alpha = max(used[0][(word,)] - discount, 0) / total
            mass = sum(max(c - discount, 0) for c in used[0].values()) / total
            return alpha + (1 - mass) / len(targets)
        table = used[len(ctx)]
        followers = {g: c for g, c in table.items() if g[:-1] == ctx}
        lower = prob(word, ctx[1:])
        if not followers:
            return lower
        total = sum(followers.values())
        gamma = discount * len(followers) / total
        return max(table[(*ctx, word)] - discount, 0) / total + gamma * lower

    return prob


def test_kneser_ney_trigram_matches_reference_implementation(rng: np.random.Generator) -> None:
    sentences = random_corpus(rng, n_sentences=30, n_words=8)
    lm = NGramModel(3, smoothing="kneser_ney", discount=0.6).fit(sentences, 8)
    prob = reference_kneser_ney(sentences, 8, 0.6)
    for ctx in [(BOS_ID, BOS_ID), (BOS_ID, A), (A, B), (C, D), (7, 7), (UNK_ID, A)]:
        expected = [prob(w, ctx) if w != BOS_ID else 0.0 for w in range(8)]
        np.testing.assert_allclose(np.exp(lm.log_prob_next(ctx)), expected, rtol=1e-12, atol=1e-15)


def test_discount_none_estimates_one_per_order(rng: np.random.Generator) -> None:
    lm = NGramModel(3, discount=None).fit(random_corpus(rng, n_sentences=200), 12)
    assert lm.discounts_.shape == (3,)
    assert np.all((lm.discounts_ >= 0.1) & (lm.discounts_ <= 1.0))
    assert np.isnan(NGramModel(2, smoothing="mle").fit([[A]], 5).discounts_).all()


def test_unknown_word_gets_small_positive_probability(rng: np.random.Generator) -> None:
    sentences = random_corpus(rng)
    for smoothing in SMOOTHINGS:
        lm = NGramModel(3, smoothing=smoothing).fit(sentences, 12)
        p_unk = np.exp(lm.log_prob(UNK_ID, [A, B]))
        assert 0 < p_unk < 0.05
    # Words mapped to UNK in training give UNK their counts.
    lm = NGramModel(2, smoothing="mle", floor=0.0).fit([[A, UNK_ID], [UNK_ID]], 5)
    np.testing.assert_allclose(np.exp(lm.log_prob(UNK_ID, [])), 0.5)


def test_score_sentence_sums_conditional_log_probs(rng: np.random.Generator) -> None:
    sentences = random_corpus(rng)
    lm = NGramModel(3).fit(sentences, 12)
    s = [A, B, C, 9]
    expected = (
        lm.log_prob(A, [])
        + lm.log_prob(B, [A])
        + lm.log_prob(C, [A, B])
        + lm.log_prob(9, [A, B, C])
        + lm.log_prob(EOS_ID, s)
    )
    np.testing.assert_allclose(lm.score_sentence(s), expected)
    np.testing.assert_allclose(lm.score_sentence([]), lm.log_prob(EOS_ID, []))
    with pytest.raises(ValueError, match="without BOS/EOS"):
        lm.score_sentence([A, EOS_ID])


def test_to_arrays_round_trip_without_pickle(rng: np.random.Generator) -> None:
    sentences = random_corpus(rng)
    for lm in (
        NGramModel(3, discount=None).fit(sentences, 12),
        NGramModel(2, smoothing="mle", end_token=False, floor=1e-4).fit(sentences, 12),
    ):
        buffer = io.BytesIO()
        np.savez(buffer, **lm.to_arrays())
        buffer.seek(0)
        with np.load(buffer, allow_pickle=False) as arrays:
            loaded = NGramModel.from_arrays(dict(arrays))
        assert (
            loaded.order,
            loaded.smoothing,
            loaded.discount,
            loaded.end_token,
            loaded.floor,
        ) == (lm.order, lm.smoothing, lm.discount, lm.end_token, lm.floor)
        for context in contexts_to_check(rng, sentences, 12):
            np.testing.assert_array_equal(loaded.log_prob_next(context), lm.log_prob_next(context))


def test_log_prob_next_is_cached_and_read_only(rng: np.random.Generator) -> None:
    lm = NGramModel(3).fit(random_corpus(rng), 12)
    first = lm.log_prob_next([A, B])
    assert lm.log_prob_next([BOS_ID, A, B]) is first  # only the last order-1 ids matter
    with pytest.raises(ValueError, match="read-only"):
        first[0] = 0.0


def test_fit_rejects_invalid_input() -> None:
    with pytest.raises(ValueError, match="BOS/EOS"):
        NGramModel(2).fit([[A, BOS_ID]], N_WORDS)
    with pytest.raises(ValueError, match="ids must lie"):
        NGramModel(2).fit([[A, N_WORDS]], N_WORDS)
    with pytest.raises(ValueError, match="smoothing"):
        NGramModel(2, smoothing="laplace").fit([[A]], N_WORDS)
    with pytest.raises(ValueError, match="discount"):
        NGramModel(2, discount=1.5).fit([[A]], N_WORDS)
    with pytest.raises(ValueError, match="order"):
        NGramModel(0).fit([[A]], N_WORDS)
    with pytest.raises(ValueError, match="no tokens"):
        NGramModel(2, end_token=False).fit([[]], N_WORDS)
    with pytest.raises(ValueError, match="too high"):
        NGramModel(6).fit([[A]], 5000)
    lm = NGramModel(2).fit([[A]], N_WORDS)
    with pytest.raises(ValueError, match="context ids"):
        lm.log_prob_next([N_WORDS])
    with pytest.raises(ValueError, match="not fitted"):
        NGramModel(2).log_prob_next([])


def seen_suffix(lm: NGramModel, history: list[int]) -> tuple[int, ...]:
    """The longest suffix of the padded history that is a stored context (white-box)."""
    ctx = lm._context(history)
    for j in range(len(ctx), 0, -1):
        if lm._key(ctx[len(ctx) - j :]) in lm._ctx_index[j]:
            return ctx[len(ctx) - j :]
    return ()


@pytest.mark.parametrize(
    ("smoothing", "order", "floor"),
    [
        ("kneser_ney", 3, 0.0),
        ("witten_bell", 4, 0.0),
        ("mle", 3, 1e-3),
        ("mle", 2, 0.0),
        ("kneser_ney", 1, 0.0),
    ],
)
def test_backoff_graph_describes_the_model(
    smoothing: str, order: int, floor: float, rng: np.random.Generator
) -> None:
    sentences = random_corpus(rng, n_sentences=25, n_words=9)
    lm = NGramModel(order, smoothing=smoothing, floor=floor).fit(sentences, 9)
    graph = lm.backoff_graph()
    assert graph.state_start[-1] == len(graph.entry_word)
    assert np.all(np.diff(graph.state_start) > 0)
    assert np.all(graph.state_parent[1:] < np.arange(1, graph.n_states))
    histories = [
        list(h)
        for n in range(order)
        for h in itertools.product(range(9), repeat=n)
        if BOS_ID not in h[1:] and EOS_ID not in h
    ][:400]
    for history in histories:
        state = lm.context_state(history)
        log_p = lm.log_prob_next(history)
        # Stored words are exact; all others are bounded by backoff and floor.
        entries = slice(graph.state_start[state], graph.state_start[state + 1])
        words = graph.entry_word[entries]
        np.testing.assert_allclose(graph.entry_log_prob[entries], log_p[words], rtol=1e-12)
        others = np.setdiff1d(np.arange(9), [*words, BOS_ID])  # BOS is never predicted
        if graph.state_parent[state] >= 0:  # a seen context c: others are backed off to c[1:]
            context = seen_suffix(lm, history)
            if smoothing == "mle":
                expected = np.full(9, graph.log_floor)
            else:
                with np.errstate(divide="ignore"):
                    expected = graph.state_log_backoff[state] + np.log(lm._prob_vector(context[1:]))
            np.testing.assert_allclose(log_p[others], expected[others], rtol=1e-12)
        # The state after each word is the state of the longer history.
        children = lm.child_states(history)
        for w in range(3, 9):
            assert children[w] == lm.context_state([*lm._context(history), w])
        np.testing.assert_array_equal(
            graph.entry_next[entries], [lm.context_state([*lm._context(history), w]) for w in words]
        )


def test_log_prob_next_is_safe_from_many_threads():
    """One model serves concurrent requests: a tiny cache evicting all the time must not fail."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(11)
    sentences = [list(rng.integers(3, 40, size=rng.integers(2, 8))) for _ in range(300)]
    model = NGramModel(3, cache_size=2).fit(sentences, 40)
    contexts = [tuple(rng.integers(3, 40, size=2)) for _ in range(400)]
    expected = [NGramModel(3, cache_size=0).fit(sentences, 40).log_prob_next(c) for c in contexts]

    def work(i: int) -> bool:
        return bool(np.array_equal(model.log_prob_next(contexts[i]), expected[i]))

    with ThreadPoolExecutor(8) as pool:
        assert all(pool.map(work, range(len(contexts))))
