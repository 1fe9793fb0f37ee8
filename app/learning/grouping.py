"""Motion symbols from the crowd: which segments mean the same motion.

The paper gives every segment its own symbol (``"per-segment"``). Pooling segments that share a
meaning gives each HMM many performances to learn from. No labels are given; two methods:

``"sentences"``
    Each segment becomes a TF-IDF vector of its sentences' words and average-linkage clustering
    on cosine distance cuts the tree at ``distance_threshold``. One fixed cut suits one crowd:
    sentences that differ in one meaning-bearing word ("turns left" / "turns right") merge.

``"words-motion"`` (:func:`split_by_words_and_motion`)
    Granularity from the data, with both kinds of evidence. Sentences are compared after their
    subjects are removed and their words stemmed.

    1. The segments' sentence profiles (TF-IDF of the share of a segment's annotators using
       each word) are agglomerated by average linkage, except that two groups never merge when
       they share no key word (a word at least half of a group's segments say) or their motions
       differ.
    2. Sentences that differ in one word ("to the left" / "to the right") agglomerate early, so
       each group is then split top down where a word (used by at least ``word_share`` of a
       segment's annotators) separates segments whose motions differ.

    Motions differ when some segment descriptor (``app.motion.descriptors``: turn, travel,
    which wrist moves, ...) differs by Student's t-test at level ``alpha``, Bonferroni-corrected
    for every descriptor and candidate word (words splitting a group alike count once), with a
    large effect (|Cohen's d| >= ``min_effect``); each side of a word split keeps ``min_side``
    segments. So "walks to the left" and "walks to the right" part once the motion tells them
    apart; a crowd that writes "left hand" or "right hand" at random for the same waves keeps
    one symbol; "bows" and "waves" stay apart however few segments say them.

    With ``prior_df`` > 0 the tests are moderated (limma's empirical-Bayes t-test): a first
    pass gives symbols, the median of their within-symbol variances is the usual spread of a
    descriptor among performances of one motion, and a second pass shrinks each test's variance
    towards it. A small crowd's single "kicks forward" and "runs forward" then part when their
    motions differ by several usual spreads, where a plain t-test has no power at all.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

GROUPINGS = frozenset({"per-segment", "sentences", "words-motion"})


def tfidf_vectors(segment_tokens: Sequence[Sequence[Sequence[str]]]) -> np.ndarray:
    """TF-IDF of each segment's pooled sentences, rows L2-normalised.

    Parameters
    ----------
    segment_tokens : per segment, its sentences as token lists

    Returns
    -------
    array, shape (n_segments, n_words)
    """
    words = sorted({w for sentences in segment_tokens for s in sentences for w in s})
    index = {w: i for i, w in enumerate(words)}
    tf = np.zeros((len(segment_tokens), len(words)))
    for row, sentences in enumerate(segment_tokens):
        for sentence in sentences:
            for w in sentence:
                tf[row, index[w]] += 1.0
        tf[row] /= max(1, sum(len(s) for s in sentences))
    document_frequency = (tf > 0).sum(axis=0)
    idf = np.log(len(segment_tokens) / np.maximum(document_frequency, 1))
    vectors = tf * idf
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    unit: np.ndarray = vectors / np.where(norms > 0, norms, 1.0)
    return unit


def _first_appearance_order(raw: np.ndarray) -> np.ndarray:
    _, first = np.unique(raw, return_index=True)
    order = {label: rank for rank, label in enumerate(raw[np.sort(first)])}
    return np.array([order[label] for label in raw])


def word_shares(segment_words: Sequence[Sequence[Sequence[str]]]) -> tuple[np.ndarray, list[str]]:
    """Share of each segment's sentences that use each word.

    Returns
    -------
    shares : array, shape (n_segments, n_words)
    words : the words, in column order (sorted)
    """
    words = sorted({w for sentences in segment_words for s in sentences for w in s})
    index = {w: i for i, w in enumerate(words)}
    shares = np.zeros((len(segment_words), len(words)))
    for row, sentences in enumerate(segment_words):
        for sentence in sentences:
            for w in set(sentence):
                shares[row, index[w]] += 1.0 / len(sentences)
    return shares, words


@dataclass(frozen=True)
class Split:
    """One accepted split of a group (for logs and tests)."""

    n_segments: int
    word: str
    descriptor: int
    p_value: float  # Bonferroni-corrected
    n_with: int
    n_without: int


def t_test_p_values(
    a: np.ndarray,
    b: np.ndarray,
    *,
    prior_variance: np.ndarray | None = None,
    prior_df: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Two-sided Student t-test p-values (pooled variance) and |Cohen's d| per column.

    The pooled variance borrows the larger side's spread, so two similar segments against a
    dozen are not "significantly different" just because two values happen to agree (Welch's
    test would trust their near-zero variance).

    With ``prior_variance`` the test is moderated (Smyth's limma, 2004): the pooled variance is
    shrunk towards the prior with ``prior_df`` pseudo degrees of freedom, which are added to the
    test's, so even one segment against one has a test, judged on the spread that performances
    of one motion usually have; never below the sides' own pooled variance.

    Parameters
    ----------
    a, b : arrays, shape (n_a, n_columns) and (n_b, n_columns), n_a + n_b >= 3 (or >= 2 with a
        prior)
    prior_variance : array, shape (n_columns,), the usual within-motion variance
        (:func:`within_symbol_variance`)

    Returns
    -------
    p : array, shape (n_columns,); 1 where a column is constant
    effect : array, shape (n_columns,), |mean difference| / pooled standard deviation
    """
    from scipy.special import stdtr

    n_a, n_b = len(a), len(b)
    df: float = n_a + n_b - 2
    spread = (n_a - 1) * a.var(axis=0, ddof=1 if n_a > 1 else 0) + (n_b - 1) * b.var(
        axis=0, ddof=1 if n_b > 1 else 0
    )
    if prior_variance is not None and prior_df > 0:
        # The prior adds evidence of spread; it never makes the sides' own spread smaller.
        own = spread / max(df, 1)
        spread = spread + prior_df * prior_variance
        df = df + prior_df
        pooled = np.maximum(spread / df, own if n_a + n_b > 2 else 0.0)
    else:
        pooled = spread / df
    difference = np.abs(a.mean(axis=0) - b.mean(axis=0))
    flat = pooled <= 1e-24
    pooled = np.where(flat, 1.0, pooled)
    t = difference / np.sqrt(pooled * (1.0 / n_a + 1.0 / n_b))
    p = np.where(flat, 1.0, 2.0 * stdtr(df, -t))
    return p, difference / np.sqrt(pooled)


def motion_differs(
    descriptors: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    *,
    alpha: float,
    min_effect: float,
    n_comparisons: int = 1,
    prior_variance: np.ndarray | None = None,
    prior_df: float = 0.0,
) -> tuple[bool, float, int]:
    """Whether some descriptor differs between two sets of segments.

    Student's t-test on each descriptor (moderated by ``prior_variance`` where given),
    Bonferroni-corrected for the descriptors and ``n_comparisons`` other comparisons, counted
    only with |Cohen's d| >= ``min_effect``. Without a prior, a side of one segment is no
    evidence of a difference.

    Returns
    -------
    differs, corrected p-value of the best descriptor, its index
    """
    moderated = prior_variance is not None and prior_df > 0
    if len(first) < 1 or len(second) < 1 or (not moderated and min(len(first), len(second)) < 2):
        return False, 1.0, -1  # one segment is no evidence
    p, effect = t_test_p_values(
        descriptors[first], descriptors[second], prior_variance=prior_variance, prior_df=prior_df
    )
    p = np.where(effect >= min_effect, p, 1.0)
    best = int(np.argmin(p))
    corrected = min(1.0, float(p[best]) * descriptors.shape[1] * max(1, n_comparisons))
    return corrected < alpha, corrected, best


def within_symbol_variance(
    descriptors: np.ndarray, symbols: np.ndarray, resolution: np.ndarray | None = None
) -> np.ndarray | None:
    """The usual spread of each descriptor among one symbol's segments: the median over the
    symbols with two or more segments of their variance (a median, so the few symbols that
    still merge different motions do not set it), and never below ``resolution`` squared (a
    difference smaller than the resolution is no different motion, however still most motions
    hold that descriptor). ``None`` when no symbol has two segments.
    """
    variances = [
        descriptors[symbols == s].var(axis=0, ddof=1)
        for s in np.unique(symbols)
        if int((symbols == s).sum()) >= 2
    ]
    if not variances:
        return None
    usual: np.ndarray = np.median(np.array(variances), axis=0)
    if resolution is not None:
        usual = np.maximum(usual, np.asarray(resolution, dtype=float) ** 2)
    return usual


def _sentence_groups(
    profiles: np.ndarray,
    says: np.ndarray,
    descriptors: np.ndarray,
    *,
    alpha: float,
    min_effect: float,
    min_shared_words: int,
    prior_variance: np.ndarray | None = None,
    prior_df: float = 0.0,
) -> list[np.ndarray]:
    """Average-linkage agglomeration of the sentence profiles, with two cannot-link rules.

    The closest two groups (mean cosine distance between their segments' profiles) merge
    unless they share fewer than ``min_shared_words`` key words (a group's key words are those
    at least half of its segments say) or their motions differ (:func:`motion_differs`); such a
    pair is never proposed again and the next closest is tried, until no pair may merge.
    """
    n = len(profiles)
    if n < 2:
        return [np.arange(n)]
    vectors = profiles.copy()
    vectors[~vectors.any(axis=1), 0] = 1.0  # words that occur everywhere: stand alone
    unit = vectors / np.linalg.norm(vectors, axis=1, keepdims=True)
    distance = np.clip(1.0 - unit @ unit.T, 0.0, 2.0)
    np.fill_diagonal(distance, np.inf)
    members: dict[int, np.ndarray] = {i: np.array([i]) for i in range(n)}
    support = says.astype(float)  # per group: share of its segments saying each word
    while True:
        flat = int(np.argmin(distance))
        a, b = divmod(flat, n)
        if not np.isfinite(distance[a, b]):
            break
        shared = int(((support[a] >= 0.5) & (support[b] >= 0.5)).sum()) >= min_shared_words
        differs = (
            not shared
            or motion_differs(
                descriptors,
                members[a],
                members[b],
                alpha=alpha,
                min_effect=min_effect,
                prior_variance=prior_variance,
                prior_df=prior_df,
            )[0]
        )
        if differs:
            distance[a, b] = distance[b, a] = np.inf
            continue
        size_a, size_b = len(members[a]), len(members[b])
        # Lance-Williams update for average linkage; a pair that may not merge stays apart.
        blocked = ~np.isfinite(distance[a]) | ~np.isfinite(distance[b])
        merged = (size_a * distance[a] + size_b * distance[b]) / (size_a + size_b)
        merged[blocked] = np.inf
        distance[a], distance[:, a] = merged, merged
        distance[a, a] = np.inf
        distance[b], distance[:, b] = np.inf, np.inf
        support[a] = (size_a * support[a] + size_b * support[b]) / (size_a + size_b)
        members[a] = np.concatenate([members[a], members.pop(b)])
    return list(members.values())


def _word_splits(
    group: np.ndarray,
    says: np.ndarray,
    words: list[str],
    descriptors: np.ndarray,
    *,
    alpha: float,
    min_side: int,
    min_effect: float,
    splits: list[Split],
    prior_variance: np.ndarray | None = None,
    prior_df: float = 0.0,
) -> list[np.ndarray]:
    """Split ``group`` recursively by the word whose sides' motions differ most (module doc)."""
    pending, done = [group], []
    while pending:
        current = pending.pop()
        counts = says[current].sum(axis=0)
        candidates: list[int] = []
        partitions: set[bytes] = set()
        for column in np.flatnonzero((counts >= min_side) & (counts <= len(current) - min_side)):
            # Words that split the group the same way ("walk", "walking") are one candidate.
            w = int(column)
            mask = says[current, w]
            key = (mask if mask[0] else ~mask).tobytes()
            if key not in partitions:
                partitions.add(key)
                candidates.append(w)
        best: tuple[float, int, int] | None = None
        for w in candidates:
            differs, p, d = motion_differs(
                descriptors,
                current[says[current, w]],
                current[~says[current, w]],
                alpha=alpha,
                min_effect=min_effect,
                n_comparisons=len(candidates),
                prior_variance=prior_variance,
                prior_df=prior_df,
            )
            if differs and (best is None or p < best[0]):
                best = (p, w, d)
        if best is None:
            done.append(current)
            continue
        p, chosen, d = best
        inside, outside = current[says[current, chosen]], current[~says[current, chosen]]
        splits.append(Split(len(current), words[chosen], d, p, len(inside), len(outside)))
        pending += [outside, inside]
    return done


def split_by_words_and_motion(
    segment_words: Sequence[Sequence[Sequence[str]]],
    descriptors: np.ndarray,
    *,
    alpha: float = 0.01,
    word_share: float = 1.0 / 3.0,
    min_side: int = 3,
    min_effect: float = 1.0,
    min_shared_words: int = 1,
    merge_alpha: float = 0.05,
    function_words: frozenset[str] = frozenset(),
    prior_df: float = 0.0,
    resolution: np.ndarray | None = None,
) -> tuple[np.ndarray, list[Split]]:
    """The ``"words-motion"`` grouping (module docstring).

    Parameters
    ----------
    segment_words : per segment, its sentences as word lists (stems, subjects removed)
    descriptors : array, shape (n_segments, n_descriptors), e.g. ``segment_descriptor`` rows

    Returns
    -------
    symbols : array of int, shape (n_segments,), numbered in order of first appearance
    splits : the word splits made in the second stage, in order
    """
    n = len(segment_words)
    descriptors = np.asarray(descriptors, dtype=float)
    if descriptors.shape[0] != n:
        raise ValueError(f"{n} segments but {descriptors.shape[0]} descriptor rows")
    if not 0 < alpha < 1 or not 0 < word_share <= 1 or min_side < 2:
        raise ValueError(
            f"need 0 < alpha < 1, 0 < word_share <= 1, min_side >= 2 "
            f"(got {alpha}, {word_share}, {min_side})"
        )
    shares, words = word_shares(segment_words)
    says = shares >= word_share - 1e-12
    # Articles and forms of "be" relate every sentence to every other: not evidence.
    content = np.array([w not in function_words for w in words], dtype=bool)
    idf = np.log(n / np.maximum((shares > 0).sum(axis=0), 1))
    profiles = shares * idf
    profiles /= np.maximum(np.linalg.norm(profiles, axis=1, keepdims=True), 1e-12)

    def grouped(prior_variance: np.ndarray | None) -> tuple[np.ndarray, list[Split]]:
        splits: list[Split] = []
        groups: list[np.ndarray] = []
        for group in _sentence_groups(
            profiles,
            says & content,
            descriptors,
            alpha=merge_alpha,
            min_effect=min_effect,
            min_shared_words=min_shared_words,
            prior_variance=prior_variance,
            prior_df=prior_df,
        ):
            groups += _word_splits(
                group,
                says,
                words,
                descriptors,
                alpha=alpha,
                min_side=min_side,
                min_effect=min_effect,
                splits=splits,
                prior_variance=prior_variance,
                prior_df=prior_df,
            )
        raw = np.empty(n, dtype=int)
        for label, group in enumerate(groups):
            raw[group] = label
        return _first_appearance_order(raw), splits

    symbols, splits = grouped(None)
    if prior_df > 0:
        # Second pass: the first pass's symbols say how much performances of one motion
        # usually vary, which lets even two single segments be told apart.
        prior_variance = within_symbol_variance(descriptors, symbols, resolution)
        if prior_variance is not None:
            symbols, splits = grouped(prior_variance)
    return symbols, splits


def group_segments(
    segment_tokens: Sequence[Sequence[Sequence[str]]],
    *,
    method: str = "sentences",
    distance_threshold: float = 0.6,
) -> np.ndarray:
    """Symbol index of every segment for the text-only methods (see
    :func:`split_by_words_and_motion` for ``"words-motion"``).

    Returns
    -------
    array of int, shape (n_segments,)
        Symbols numbered 0..n_symbols-1 in order of first appearance.
    """
    if method not in GROUPINGS:
        raise ValueError(f"grouping must be one of {sorted(GROUPINGS)} (got {method!r})")
    if method == "words-motion":
        raise ValueError(
            "the words-motion grouping needs descriptors: use split_by_words_and_motion"
        )
    n = len(segment_tokens)
    if method == "per-segment" or n < 2:
        return np.arange(n)
    from scipy.cluster.hierarchy import fcluster, linkage

    vectors = tfidf_vectors(segment_tokens)
    empty = ~vectors.any(axis=1)
    # A segment whose words all occur everywhere has a zero vector; keep it on its own.
    vectors[empty, 0] = 1.0
    tree = linkage(vectors, method="average", metric="cosine")
    raw = fcluster(tree, t=distance_threshold, criterion="distance")
    return _first_appearance_order(raw)
