from app.learning.phrasing import learn_subject_phrases, meaning_key, split_subject, stems
from app.learning.text import tokenize


def sentences(*texts):
    return [tokenize(t) for t in texts]


def test_learn_subject_phrases_finds_the_crowds_own_subjects():
    subjects = learn_subject_phrases(
        sentences(
            "A person bows.",
            "A human bows.",
            "A person walks forward.",
            "A human walks forward.",
            "The person walks forward",
            "The person bows",
            "Subject bows shortly.",  # one shared continuation only: not enough
            "A person waves with both hands.",
        ),
        seeds=("a person",),
    )
    assert ("a", "human") in subjects and ("the", "person") in subjects
    assert ("subject",) not in subjects
    # A verb phrase is not a subject even though "forward" follows it elsewhere.
    assert ("a", "person", "walks") not in subjects


def test_split_subject_takes_the_shortest_known_opening():
    subjects = frozenset({("a", "person"), ("a", "person", "is"), ("he",)})
    assert split_subject(tokenize("A person is walking"), subjects) == (
        ("a", "person"),
        ("is", "walking"),
    )
    assert split_subject(tokenize("walking forward"), subjects) == ((), ("walking", "forward"))
    assert split_subject(tokenize("He"), subjects) == ((), ("he",))  # nothing left after it


def test_meaning_key_ignores_subject_form_and_articles_not_prepositions():
    assert meaning_key(tokenize("is walking forward")) == meaning_key(tokenize("walks forward"))
    assert meaning_key(tokenize("waves the hands")) == meaning_key(tokenize("waves hands"))
    assert meaning_key(tokenize("walks to the left")) != meaning_key(tokenize("walks left"))
    assert stems(["bows", "bowing", "bow"]) == ("bow", "bow", "bow")
