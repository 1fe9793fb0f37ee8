"""Sentence quality rules, one by one with their messages, and the check endpoint."""

from __future__ import annotations

import pytest

from app.annotation.quality import (
    check_sentence,
    normalise_subject,
    normalise_whitespace,
    require_good_sentence,
)
from app.errors import InvalidInput
from tests.utils import make_user


def problems(sentence: str, *, max_chars: int = 300, min_words: int = 3) -> list[str]:
    return check_sentence(sentence, max_chars=max_chars, min_words=min_words).problems


@pytest.mark.parametrize(
    "sentence",
    [
        "A person walks forward.",
        "He waves his right hand twice, then stops.",
        "The person's arm swings; he's walking in a t-pose...",
        "Someone jumps 3 times",
        "a person bends < 90 degrees",  # a lone "<" is text, not markup
        "She does a backflip and lands",  # a few unknown words are fine
    ],
)
def test_check_sentence_accepts_plain_descriptions(sentence):
    assert problems(sentence) == []


def test_normalise_whitespace_collapses_every_kind():
    assert normalise_whitespace("  a\tperson \n\u00a0walks  ") == "a person walks"
    result = check_sentence(" A  person\twalks\n", max_chars=300, min_words=3)
    assert result.ok and result.sentence == "A person walks"


def test_check_sentence_rejects_empty():
    assert problems("   \n ") == ["the sentence is empty: describe the motion in a few words"]


def test_check_sentence_rejects_too_long():
    sentence = "a person walks " * 30
    assert problems(sentence, max_chars=100) == [
        f"the sentence has {len(sentence.strip())} characters; shorten it to at most 100"
    ]


def test_check_sentence_rejects_too_few_words():
    assert problems("person walks", min_words=3) == [
        "the sentence has 2 words; write at least 3",
        "the sentence uses 2 distinct words; use at least 3 different words",
    ]
    assert problems("a person walks", min_words=4) == ["the sentence has 3 words; write at least 4"]


def test_check_sentence_rejects_too_few_distinct_words():
    assert problems("walk walk walk walk") == [
        "the sentence uses 1 distinct word; use at least 3 different words"
    ]


def test_check_sentence_rejects_misspelled_words_and_names_them():
    assert problems("asdf qwer zxcv walks") == [
        "3 of 4 words are not English words in the dictionary ('asdf', 'qwer', 'zxcv'); "
        "check the spelling and write in English"
    ]
    # One unknown word in four is allowed (75 % known).
    assert problems("a person walks blarghs") == []


def test_check_sentence_rejects_run_of_punctuation():
    assert problems("A person jumps high?!?") == [
        "remove the run of punctuation '?!?'; one mark is enough"
    ]


def test_check_sentence_rejects_much_punctuation():
    assert problems("a, b, c; d! e? f.") == [
        "6 of 17 characters are punctuation or symbols; use at most 15% (plain words and an "
        "occasional comma or full stop)"
    ]


def test_check_sentence_rejects_links():
    assert problems("see http://example.com for the motion") == [
        "remove the link 'http://example.com'; describe the motion in words"
    ]


def test_check_sentence_rejects_markup():
    found = problems("<b>a person walks forward slowly</b>")
    assert found[0] == "remove the markup '<b>'; write plain text"


def test_check_sentence_rejects_control_characters():
    assert problems("a person\x00 walks fast") == [
        "remove the invisible control characters (U+0000)"
    ]


def test_require_good_sentence_joins_every_problem():
    with pytest.raises(InvalidInput) as info:
        require_good_sentence("xqzvk!!!", max_chars=300, min_words=3)
    message = str(info.value)
    assert message.startswith("sentence rejected: the sentence has 1 word; write at least 3; ")
    assert "'xqzvk'" in message and "'!!!'" in message


def test_normalise_subject_limits():
    assert normalise_subject("  the  dancer ") == "the dancer"
    with pytest.raises(InvalidInput, match="subject is empty"):
        normalise_subject("  ")
    with pytest.raises(InvalidInput, match="subject has 65 characters; shorten it to at most 64"):
        normalise_subject("x" * 65)


def test_check_sentence_endpoint_lists_problems(client, session_factory):
    _, headers = make_user(session_factory, "annotator")
    good = client.post(
        "/api/v1/sentences/check", json={"sentence": " A person  waves "}, headers=headers
    )
    assert good.status_code == 200
    assert good.json() == {"ok": True, "sentence": "A person waves", "problems": []}
    bad = client.post("/api/v1/sentences/check", json={"sentence": "wave!!!"}, headers=headers)
    assert bad.status_code == 200 and bad.json()["ok"] is False
    assert "remove the run of punctuation '!!!'; one mark is enough" in bad.json()["problems"]


def test_check_sentence_endpoint_needs_sign_in(client):
    response = client.post("/api/v1/sentences/check", json={"sentence": "a person walks"})
    assert response.status_code == 401


def test_rejected_sentence_lists_problems_whole_even_with_semicolons(client, session_factory):
    from tests.utils.clips import add_clip

    # Problems carry ";" inside ("...1 word; write at least 3"): the body lists them one by one,
    # so a page never has to split the joined message.
    settings = client.app.state.settings
    clip = add_clip(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    response = client.post(
        f"/api/v1/clips/{clip.id}/annotations",
        json={"time_s": 0.5, "subject": "he", "sentence": "xqzvk!!!"},
        headers=headers,
    )
    assert response.status_code == 422
    body = response.json()
    assert body["problems"][0] == "the sentence has 1 word; write at least 3"
    assert body["detail"] == "sentence rejected: " + "; ".join(body["problems"])


def test_favicon_is_served(client):
    response = client.get("/favicon.ico")
    assert response.status_code == 200 and response.headers["content-type"] == "image/svg+xml"
    assert client.get("/static/favicon.svg").status_code == 200
