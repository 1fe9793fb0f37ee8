"""Sentence quality checks, as the KIT Motion Annotation Tool had them.

A sentence is first whitespace-normalised (every run of Unicode whitespace becomes one space, the
ends are stripped); that text is what is checked and what is stored, exactly as typed otherwise
(case, punctuation and markup are kept; pages render it escaped). Then every rule below is checked
and *all* problems are reported at once, each as a sentence that says what to fix:

- not empty, at most ``max_chars`` characters;
- no control or invisible format characters (PostgreSQL cannot even store NUL);
- at least ``min_words`` words and at least ``MIN_DISTINCT_WORDS`` distinct words, words as the
  learner's tokeniser (:func:`app.learning.text.tokenize`) counts them;
- at least ``MIN_KNOWN_FRACTION`` of the alphabetic words are English words in pyspellchecker's
  offline English dictionary (digits are not spell-checked; "person's" is checked as "person");
  the message names the unknown words;
- little punctuation: punctuation and symbol characters at most ``MAX_PUNCTUATION_FRACTION`` of
  all characters (an apostrophe or hyphen inside a word is part of the word, an ellipsis counts
  as one mark), no run of three or more of them (``"!!!"``, ``"?!?"``; a plain ``"..."`` is
  allowed), no links and no markup tags.
"""

from __future__ import annotations

import logging
import re
import string
import unicodedata
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from app.errors import InvalidInput
from app.learning.text import tokenize

log = logging.getLogger(__name__)

MIN_DISTINCT_WORDS = 3
MIN_KNOWN_FRACTION = 0.75
MAX_PUNCTUATION_FRACTION = 0.15
MAX_LISTED_UNKNOWN = 5

_WHITESPACE = re.compile(r"\s+")
_PUNCTUATION_RUN = re.compile(r"[^\w\s]{3,}")
_URL = re.compile(r"(?i)\b(?:https?://|ftp://|www\.)\S+|\b\S+\.(?:com|org|net|io)(?:/\S*)?\b")
_TAG = re.compile(r"</?[A-Za-z][A-Za-z0-9-]*(?:\s[^<>]*)?/?>")
# Joiners inside a word ("he's", "t-pose") and an ellipsis are not counted as punctuation marks.
_WORD_JOINER = re.compile(r"(?<=[^\W_])['\u2019-](?=[^\W_])")
_ELLIPSIS = re.compile(r"(?<!\.)\.\.\.(?!\.)")


@dataclass(frozen=True)
class SentenceCheck:
    """The outcome of checking one sentence."""

    sentence: str  # whitespace-normalised: what would be stored
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def normalise_whitespace(text: str) -> str:
    """Each run of whitespace (tabs, newlines, no-break spaces) as one space, ends stripped."""
    return _WHITESPACE.sub(" ", text).strip()


@lru_cache(maxsize=1)
def _english() -> Any:
    # ~0.2 s to load the word list; loaded once per process on first use.
    from spellchecker import SpellChecker

    return SpellChecker(language="en")


@lru_cache(maxsize=1)
def _english_words() -> tuple[Any, int]:
    """The word list itself (a dict) and the longest word's length: immutable once loaded."""
    frequency = _english().word_frequency
    return frequency.dictionary, frequency.longest_word_length


def _unknown(words: set[str]) -> set[str]:
    """``SpellChecker.unknown(words)``, with the word list looked up directly for words of
    letters only: for those its checks reduce to the length limit (``float()`` parses no word
    of letters but nan/inf/infinity, which it checks anyway). Other words go to the library."""
    known_words, longest = _english_words()
    unknown = set()
    others = set()
    for word in words:
        if word.isalpha():
            lower = word.lower()
            if len(word) <= longest + 3 and lower not in known_words:
                unknown.add(lower)
        else:
            others.add(word)
    if others:
        unknown |= _english().unknown(others)
    return unknown


def _known(word: str) -> bool:
    """``bool(SpellChecker.known([word]))``, with the same shortcut for words of letters."""
    if word.isalpha():
        known_words, longest = _english_words()
        lower = word.lower()
        return len(lower) <= longest + 3 and lower in known_words
    return bool(_english().known([word]))


def unknown_words(words: list[str]) -> list[str]:
    """The words of ``words`` (lower-case tokens) not in the English word list, in order."""
    candidates = {w for w in words if any(c.isalpha() for c in w)}
    unknown = _unknown(candidates)
    # A possessive or contraction counts as known when its stem is ("person's", "dancers'").
    still = {w for w in unknown if "'" not in w or not _known(w.split("'")[0])}
    seen: set[str] = set()
    out = []
    for w in words:
        if w in still and w not in seen:
            seen.add(w)
            out.append(w)
    return out


def _is_punctuation(char: str) -> bool:
    return not char.isspace() and not char.isalnum() and unicodedata.category(char)[0] in "PS"


# ASCII shortcuts for the per-character rules (most sentences are ASCII): the ASCII characters
# of categories P and S are exactly string.punctuation, those of Cc are 0-31 and 127, and no
# ASCII character is Cf.
_ASCII_PUNCTUATION = frozenset(string.punctuation)
_ASCII_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def _controls(text: str) -> list[str]:
    """The control and invisible format characters (Cc, Cf) of ``text``, sorted, once each."""
    if text.isascii():
        return sorted(set(_ASCII_CONTROL.findall(text)))
    return sorted({c for c in text if unicodedata.category(c) in ("Cc", "Cf")})


def _n_punctuation(text: str) -> int:
    if text.isascii():
        return sum(c in _ASCII_PUNCTUATION for c in text)
    return sum(_is_punctuation(c) for c in text)


def check_sentence(sentence: str, *, max_chars: int, min_words: int) -> SentenceCheck:
    """Normalise ``sentence`` and list every quality problem (empty list: acceptable).

    Parameters
    ----------
    sentence : str
        As typed.
    max_chars : int
        Longest accepted sentence after whitespace normalisation.
    min_words : int
        Fewest words (tokens) accepted; at least ``MIN_DISTINCT_WORDS`` distinct words are
        needed as well.
    """
    text = normalise_whitespace(sentence)
    if not text:
        return SentenceCheck(text, ["the sentence is empty: describe the motion in a few words"])
    problems = []
    if len(text) > max_chars:
        problems.append(
            f"the sentence has {len(text)} characters; shorten it to at most {max_chars}"
        )
    controls = _controls(text)
    if controls:
        names = ", ".join(f"U+{ord(c):04X}" for c in controls)
        problems.append(f"remove the invisible control characters ({names})")

    words = tokenize(text)
    if len(words) < min_words:
        problems.append(
            f"the sentence has {len(words)} word{'s' if len(words) != 1 else ''}; "
            f"write at least {min_words}"
        )
    n_distinct = len(set(words))
    if words and n_distinct < MIN_DISTINCT_WORDS:
        problems.append(
            f"the sentence uses {n_distinct} distinct word{'s' if n_distinct != 1 else ''}; "
            f"use at least {MIN_DISTINCT_WORDS} different words"
        )
    alphabetic = [w for w in words if any(c.isalpha() for c in w)]
    if alphabetic:
        unknown = unknown_words(alphabetic)
        n_unknown = sum(w in set(unknown) for w in alphabetic)
        if (len(alphabetic) - n_unknown) / len(alphabetic) < MIN_KNOWN_FRACTION:
            listed = ", ".join(repr(w) for w in unknown[:MAX_LISTED_UNKNOWN])
            more = (
                f" and {len(unknown) - MAX_LISTED_UNKNOWN} more"
                if len(unknown) > MAX_LISTED_UNKNOWN
                else ""
            )
            problems.append(
                f"{n_unknown} of {len(alphabetic)} words are not English words in the "
                f"dictionary ({listed}{more}); check the spelling and write in English"
            )

    problems.extend(_punctuation_problems(text))
    return SentenceCheck(text, problems)


def _punctuation_problems(text: str) -> list[str]:
    problems = []
    urls = _URL.findall(text)
    if urls:
        problems.append(f"remove the link {urls[0]!r}; describe the motion in words")
    tags = _TAG.findall(text)
    if tags:
        problems.append(f"remove the markup {tags[0]!r}; write plain text")
    runs = [r for r in _PUNCTUATION_RUN.findall(_URL.sub(" ", text)) if r != "..."]
    if runs:
        problems.append(f"remove the run of punctuation {runs[0]!r}; one mark is enough")
    counted = _ELLIPSIS.sub(".", _WORD_JOINER.sub("", text))
    n_punct = _n_punctuation(counted)
    if n_punct / len(text) > MAX_PUNCTUATION_FRACTION:
        problems.append(
            f"{n_punct} of {len(text)} characters are punctuation or symbols; use at most "
            f"{int(MAX_PUNCTUATION_FRACTION * 100)}% (plain words and an occasional comma or "
            "full stop)"
        )
    return problems


def require_good_sentence(sentence: str, *, max_chars: int, min_words: int) -> str:
    """The normalised sentence, or InvalidInput (422) listing every problem."""
    result = check_sentence(sentence, max_chars=max_chars, min_words=min_words)
    if not result.ok:
        raise InvalidInput(
            "sentence rejected: " + "; ".join(result.problems), problems=result.problems
        )
    return result.sentence


def normalise_subject(subject: str, *, max_chars: int = 64) -> str:
    """The subject phrase, whitespace-normalised: 1..max_chars characters, no control characters.

    Free text on purpose: ``settings.subject_words`` is what tasks *suggest*, and the list may
    change while annotations written under an older list must stay editable.
    """
    text = normalise_whitespace(subject)
    if not text:
        raise InvalidInput("subject is empty: give the sentence's subject, e.g. 'a person'")
    if len(subject) > max_chars:  # as sent, as the API schema states it
        raise InvalidInput(
            f"subject has {len(subject)} characters; shorten it to at most {max_chars}"
        )
    if _controls(text):
        raise InvalidInput("subject contains invisible control characters; remove them")
    return text
