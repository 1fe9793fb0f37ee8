from __future__ import annotations

import numpy as np
import pytest

from app.learning.text import (
    BOS,
    BOS_ID,
    EOS,
    EOS_ID,
    UNK,
    UNK_ID,
    Vocabulary,
    normalise_sentence,
    tokenize,
)


@pytest.mark.parametrize(
    ("sentence", "tokens"),
    [
        ("A person walks forward.", ["a", "person", "walks", "forward"]),
        ("  The MAN\tturns,\n then   stops!  ", ["the", "man", "turns", "then", "stops"]),
        ("He walks-back slowly", ["he", "walks", "back", "slowly"]),
        ("side-step to the left", ["side", "step", "to", "the", "left"]),
        (
            "Don't stop; it's the person's turn",
            ["don't", "stop", "it's", "the", "person's", "turn"],
        ),
        ("She doesn\u2019t jump", ["she", "doesn't", "jump"]),
        ("\u201cWave\u201d the hand \u2014 twice", ["wave", "the", "hand", "twice"]),
        ("'quickly' said the dancers'", ["quickly", "said", "the", "dancers"]),
        ('He said "run" (fast)', ["he", "said", "run", "fast"]),
        (
            "Jumps 3 times, 1.5 metres, 1,000 steps",
            ["jumps", "3", "times", "1.5", "metres", "1000", "steps"],
        ),
        ("counts 1,2,3", ["counts", "1", "2", "3"]),
        ("the 2nd kick", ["the", "2nd", "kick"]),
        ("walks/runs", ["walks", "runs"]),
        ("Stra\u00dfe caf\u00e9", ["strasse", "caf\u00e9"]),
        ("\uff37\uff41\uff4c\uff4b", ["walk"]),  # full-width letters (NFKC)
        ("...!?", []),
        ("", []),
    ],
)
def test_tokenize_sentence(sentence: str, tokens: list[str]) -> None:
    assert tokenize(sentence) == tokens


def test_tokenize_rejects_non_string() -> None:
    with pytest.raises(ValueError, match="must be a str"):
        tokenize(["a", "list"])  # type: ignore[arg-type]


def test_normalise_sentence_equal_for_surface_variants() -> None:
    variants = ["A person walks forward.", "a PERSON walks   forward", " a person, walks forward!"]
    keys = {normalise_sentence(s) for s in variants}
    assert keys == {"a person walks forward"}
    assert normalise_sentence("a person walks backward") != "a person walks forward"


def test_build_vocabulary_special_ids_then_sorted_words() -> None:
    vocab = Vocabulary.build([["walk", "a", "person"], ["a", "run"]])
    assert vocab.words == (UNK, BOS, EOS, "a", "person", "run", "walk")
    assert (vocab.index(UNK), vocab.index(BOS), vocab.index(EOS)) == (UNK_ID, BOS_ID, EOS_ID)
    assert len(vocab) == 7
    assert "run" in vocab and "jump" not in vocab


def test_build_vocabulary_min_count_sends_rare_words_to_unk() -> None:
    vocab = Vocabulary.build([["a", "b"], ["a", "c"], ["a", "b"]], min_count=2)
    assert vocab.words == (UNK, BOS, EOS, "a", "b")
    assert vocab.index("c") == UNK_ID
    np.testing.assert_array_equal(vocab.encode(["a", "c", "b"]), [3, UNK_ID, 4])


def test_encode_decode_round_trip() -> None:
    vocab = Vocabulary.build([tokenize("A person walks forward"), tokenize("a person runs")])
    tokens = tokenize("a person runs forward")
    ids = vocab.encode(tokens)
    assert ids.dtype == np.int64
    assert vocab.decode(ids) == tokens
    assert vocab.decode([BOS_ID, *ids.tolist(), EOS_ID], skip_special=True) == tokens
    assert vocab.decode([BOS_ID, UNK_ID]) == [BOS, UNK]
    assert vocab.encode([]).shape == (0,)


def test_vocabulary_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="must start with"):
        Vocabulary(["a", "b"])
    with pytest.raises(ValueError, match="duplicates"):
        Vocabulary([UNK, BOS, EOS, "a", "a"])
    with pytest.raises(ValueError, match="special tokens"):
        Vocabulary.build([["a", EOS]])
    with pytest.raises(ValueError, match="token sequences"):
        Vocabulary.build(["a person walks"])
    with pytest.raises(ValueError, match="min_count"):
        Vocabulary.build([["a"]], min_count=0)
    vocab = Vocabulary.build([["a"]])
    with pytest.raises(ValueError, match="out of range"):
        vocab.decode([7])
    with pytest.raises(ValueError, match="token sequence"):
        vocab.encode("a")


def test_vocabulary_equality_follows_words() -> None:
    a = Vocabulary.build([["x", "y"]])
    b = Vocabulary(a.words)
    assert a == b and hash(a) == hash(b)
    assert a != Vocabulary.build([["x"]])
