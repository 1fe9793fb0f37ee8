"""How a crowd phrases a sentence: its subject, its stems, and its meaning.

The annotation task gives the subject ("a person", "he"), so the subject says nothing about the
motion: sentences that differ only in their subject are one description. Crowds also use
subjects the task never offered ("a human", "the person", "subject"). They are learnt from the
data: a sentence opening is a subject phrase when it stands in for a known subject phrase in front
of the same continuation at least ``min_contexts`` times ("a human bows" beside "a person bows",
"a human walks forward" beside "a person walks forward"); newly found phrases count as known in
the next round. Nothing here lists words of a particular data set; the seeds are the subject words
the task itself uses.

Stems (Snowball's English stemmer) let "bows", "bowing" and "bow" count as one word when grouping
segments; the meaning key of a sentence is its stems after the subject, without the English
articles and auxiliaries that never change what a sentence says ("a person is walking forward"
and "someone walks forward" mean the same).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from functools import lru_cache

import snowballstemmer  # type: ignore[import-untyped]

DEFAULT_SUBJECT_SEEDS: tuple[str, ...] = ("a person", "he", "she", "someone")
MAX_SUBJECT_WORDS = 3
# Closed-class English words that do not change a description's meaning (articles, forms of
# "be", possessive determiners). Prepositions and adverbs stay: "to the left" is meaning.
FUNCTION_WORDS = frozenset(
    "a an the is are was were be been being am his her its their hers".split()
)

Tokens = tuple[str, ...]

_stemmer = snowballstemmer.stemmer("english")


@lru_cache(maxsize=65536)
def stem(word: str) -> str:
    """Snowball English stem of one lower-case word ("waving" -> "wave")."""
    return str(_stemmer.stemWord(word))


def stems(tokens: Iterable[str]) -> Tokens:
    return tuple(stem(t) for t in tokens)


def learn_subject_phrases(
    sentences: Iterable[Sequence[str]],
    seeds: Iterable[str] = DEFAULT_SUBJECT_SEEDS,
    *,
    min_contexts: int = 2,
    max_words: int = MAX_SUBJECT_WORDS,
) -> frozenset[Tokens]:
    """The sentence openings that act as subjects in ``sentences`` (token lists).

    Parameters
    ----------
    sentences : token lists (see ``app.learning.text.tokenize``)
    seeds : subject phrases known in advance (the task's subject words)
    min_contexts : continuations a phrase must share with known subjects to become one
    max_words : longest subject phrase considered

    Returns
    -------
    frozenset of token tuples, the seeds (tokenised) included
    """
    known = {tuple(s.lower().split()) for s in seeds if s.strip()}
    continuations: dict[Tokens, set[Tokens]] = defaultdict(set)
    for tokens in sentences:
        tokens = tuple(tokens)
        for n in range(1, min(max_words, len(tokens) - 1) + 1):
            continuations[tokens[:n]].add(tokens[n:])
    while True:
        after_known: set[Tokens] = set()
        for phrase in known:
            after_known |= continuations.get(phrase, set())
        found = {
            opening
            for opening, rests in continuations.items()
            if opening not in known and len(rests & after_known) >= min_contexts
        }
        if not found:
            return frozenset(known)
        known |= found


def split_subject(
    tokens: Sequence[str], subjects: frozenset[Tokens], *, max_words: int = MAX_SUBJECT_WORDS
) -> tuple[Tokens, Tokens]:
    """(subject, rest) of a sentence: the shortest opening in ``subjects``, else ``()``.

    A sentence that is nothing but a subject keeps its words as the rest.
    """
    tokens = tuple(tokens)
    for n in range(1, min(max_words, len(tokens) - 1) + 1):
        if tokens[:n] in subjects:
            return tokens[:n], tokens[n:]
    return (), tokens


def meaning_key(rest: Sequence[str]) -> Tokens:
    """What a sentence says after its subject: stems without articles and forms of "be"."""
    return tuple(stem(t) for t in rest if t not in FUNCTION_WORDS)
