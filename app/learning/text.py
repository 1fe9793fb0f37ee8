"""Sentences to word ids: the tokeniser, the exact-match key, and the vocabulary.

Tokenisation rules (one function, so training, search and evaluation agree):

- Unicode is NFKC-normalised (full-width letters, ligatures) and case-folded ("Straße" ->
  "strasse").
- Words are runs of letters and digits. Everything else separates words and is dropped: commas,
  periods, quotes, brackets, slashes, underscores and hyphens. A hyphen splits: "walk-back" ->
  "walk back", "t-pose" -> "t pose", so crowd workers who write "side-step" and "side step" give
  the same sentence.
- An apostrophe between two word characters stays inside the word ("don't", "person's",
  "rock'n'roll"); leading and trailing apostrophes are quotes and are dropped ("'fast'" -> "fast",
  "dancers'" -> "dancers"). Typographic apostrophes (U+2019 and friends, backtick, acute accent)
  count as "'".
- Numbers stay as written in digits: "3 times" -> "3 times", a decimal point inside a number is
  kept ("1.5"), thousands separators are removed ("1,000" -> "1000"). Number words are not
  converted ("three" stays "three").
"""

from __future__ import annotations

import logging
import re
import unicodedata
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

log = logging.getLogger(__name__)

UNK = "<unk>"
BOS = "<s>"
EOS = "</s>"
UNK_ID = 0
BOS_ID = 1
EOS_ID = 2
SPECIAL_TOKENS: tuple[str, ...] = (UNK, BOS, EOS)

_APOSTROPHES = str.maketrans(dict.fromkeys("\u2018\u2019\u201b\u02bc\u2032`\u00b4", "'"))
# Alternatives in order: a number with thousands separators, a decimal number, a word (letters or
# digits, optionally joined by inner apostrophes).
_TOKEN = re.compile(r"\d{1,3}(?:,\d{3})+(?![\d,])|\d+(?:\.\d+)+|[^\W_]+(?:'[^\W_]+)*")


def tokenize(sentence: str) -> list[str]:
    """Split a sentence into lower-case word tokens (rules in the module docstring).

    Parameters
    ----------
    sentence : str

    Returns
    -------
    list of str
        Possibly empty (a sentence of punctuation only).
    """
    if not isinstance(sentence, str):
        raise ValueError(f"sentence must be a str, got {type(sentence).__name__}: {sentence!r}")
    text = unicodedata.normalize("NFKC", sentence).translate(_APOSTROPHES).casefold()
    return [token.replace(",", "") for token in _TOKEN.findall(text)]


def normalise_sentence(sentence: str) -> str:
    """The exact-match key of a sentence: its tokens joined by single spaces."""
    return " ".join(tokenize(sentence))


class Vocabulary:
    """Words and their ids: 0 = UNK, 1 = BOS, 2 = EOS, then the corpus words.

    Parameters
    ----------
    words : sequence of str
        All words in id order; must start with ``(UNK, BOS, EOS)`` and be unique.
    """

    def __init__(self, words: Sequence[str]) -> None:
        words = tuple(words)
        if words[:3] != SPECIAL_TOKENS:
            raise ValueError(f"words must start with {SPECIAL_TOKENS}, got {words[:3]}")
        self.words: tuple[str, ...] = words
        self._index = {word: i for i, word in enumerate(words)}
        if len(self._index) != len(words):
            duplicates = sorted(w for w, n in Counter(words).items() if n > 1)
            raise ValueError(f"words must be unique, got duplicates {duplicates[:10]}")

    @classmethod
    def build(cls, sentences: Iterable[Sequence[str]], min_count: int = 1) -> Vocabulary:
        """Collect the words seen at least ``min_count`` times, sorted, after the special tokens.

        Parameters
        ----------
        sentences : iterable of sequences of str
            Tokenised sentences (see :func:`tokenize`).
        min_count : int
            Words seen fewer times map to UNK.
        """
        if min_count < 1:
            raise ValueError(f"min_count must be >= 1, got {min_count}")
        counts: Counter[str] = Counter()
        for tokens in sentences:
            if isinstance(tokens, str):
                raise ValueError(f"sentences must be token sequences, got the string {tokens!r}")
            counts.update(tokens)
        special = sorted(set(SPECIAL_TOKENS) & counts.keys())
        if special:
            raise ValueError(f"sentences must not contain the special tokens {special}")
        kept = sorted(word for word, n in counts.items() if n >= min_count)
        log.debug(
            "vocabulary: %d of %d word types kept (min_count=%d)", len(kept), len(counts), min_count
        )
        return cls(SPECIAL_TOKENS + tuple(kept))

    def __len__(self) -> int:
        return len(self.words)

    def __contains__(self, word: object) -> bool:
        return word in self._index

    def __iter__(self) -> Iterator[str]:
        return iter(self.words)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Vocabulary) and self.words == other.words

    def __hash__(self) -> int:
        return hash(self.words)

    def __repr__(self) -> str:
        return f"Vocabulary({len(self.words)} words)"

    def index(self, word: str) -> int:
        """The id of ``word``; UNK_ID for words not in the vocabulary."""
        return self._index.get(word, UNK_ID)

    def encode(self, tokens: Sequence[str]) -> NDArray[np.int64]:
        """Token strings to ids, shape (n_tokens,); unknown words become UNK_ID."""
        if isinstance(tokens, str):
            raise ValueError(f"encode takes a token sequence, got the string {tokens!r}")
        return np.fromiter(
            (self._index.get(t, UNK_ID) for t in tokens), dtype=np.int64, count=len(tokens)
        )

    def decode(self, ids: Iterable[int], *, skip_special: bool = False) -> list[str]:
        """Ids to token strings; ``skip_special`` drops UNK, BOS and EOS."""
        words = []
        for i in ids:
            i = int(i)
            if not 0 <= i < len(self.words):
                raise ValueError(f"id {i} out of range for a vocabulary of {len(self.words)}")
            if skip_special and i < len(SPECIAL_TOKENS):
                continue
            words.append(self.words[i])
        return words
