"""The word search over sentences through its trigram index gives the plain substring answer.

``GET /clips?q=`` asks PostgreSQL's pg_trgm index or SQLite's FTS5 trigram table
(app/annotation/search_index.py); the rules stay those of the plain scan: every word a
case-insensitive substring of one of the clip's sentences (wildcards literal), annotators only
their own sentences or the clip's name. Checked here against those rules computed in Python
and against the plain ``lower(..) LIKE lower(..)`` in the same database, on random sentences,
and again after sentences are added, edited and deleted.
"""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import delete, select, text

from app.annotation import clip_library, search_index
from app.annotation.models import Annotation
from app.clips.models import Clip
from tests.utils import make_user
from tests.utils.clips import add_clip

# Few letters (so short words often match), both cases, the LIKE specials and a quote.
ALPHABET = list("abcABC") + ["%", "_", "!", '"', "x", "X"]
N_CLIPS = 6


def _sentence(rng: np.random.Generator) -> str:
    words = ["".join(rng.choice(ALPHABET, size=int(rng.integers(1, 7)))) for _ in range(3)]
    return " ".join(words)


def _query(rng: np.random.Generator, sentences: list[str], names: list[str]) -> str:
    words = []
    for _ in range(int(rng.integers(1, 4))):
        if rng.random() < 0.6:
            source = str(rng.choice(sentences + names)).split()
            source_word = str(rng.choice(source))
            start = int(rng.integers(0, len(source_word)))
            word = source_word[start : start + int(rng.integers(1, 6))]
        else:
            word = "".join(rng.choice(ALPHABET, size=int(rng.integers(1, 6))))
        words.append("".join(c.swapcase() if rng.random() < 0.3 else c for c in word))
    return " ".join(words)


def _expected(session, q: str, annotator_id: int | None) -> list[int]:
    """The plain rules in Python (ASCII: lower() is the same everywhere)."""
    rows = session.execute(select(Annotation.clip_id, Annotation.annotator_id, Annotation.sentence))
    by_clip: dict[int, list[str]] = {}
    for clip_id, author, sentence in rows:
        if annotator_id is None or author == annotator_id:
            by_clip.setdefault(clip_id, []).append(sentence.lower())
    names = {int(i): str(n) for i, n in session.execute(select(Clip.id, Clip.name))}
    out = []
    for clip_id, name in sorted(names.items()):
        sentences = by_clip.get(clip_id, [])
        if all(
            any(w.lower() in s for s in sentences)
            or (annotator_id is not None and w.lower() in name.lower())
            for w in q.split()
        ):
            out.append(clip_id)
    return out


def _plain_scan(session, q: str) -> list[int]:
    """The same words through the database's own unindexed ``lower() LIKE lower()``."""
    clip_ids = set(session.scalars(select(Clip.id)))
    for word in q.split():
        escaped = word.replace("!", "!!").replace("%", "!%").replace("_", "!_")
        clip_ids &= set(
            session.scalars(
                text(
                    "SELECT clip_id FROM annotations "
                    "WHERE lower(sentence) LIKE lower(:p) ESCAPE '!'"
                ),
                {"p": f"%{escaped}%"},
            )
        )
    return sorted(clip_ids)


def _searched(session, q: str, annotator_id: int | None) -> list[int]:
    found = clip_library.search(session=session, q=q, annotator_id=annotator_id, limit=1000)
    clips, total = found.clips, found.total
    ids = [c.id for c in clips]
    assert total == len(ids)
    # Page by page, one past the end too (with words the count comes with the page's rows):
    # the same clips in the same order, and the same total on every page.
    paged: list[int] = []
    for offset in range(0, len(ids) + 3, 3):
        paged_search = clip_library.search(
            session=session, q=q, annotator_id=annotator_id, offset=offset, limit=3
        )
        page, page_total = paged_search.clips, paged_search.total
        assert page_total == total, (q, offset)
        paged += [c.id for c in page]
    assert paged == ids, q
    return ids


def _assert_index_consistent(session) -> None:
    if session.get_bind().dialect.name == "sqlite":
        # Raises if the FTS5 table disagrees with the annotations rows (rank 1: check content).
        session.execute(
            text(
                f"INSERT INTO {search_index.SEARCH_TABLE}({search_index.SEARCH_TABLE}, rank) "
                "VALUES ('integrity-check', 1)"
            )
        )


def _check_queries(session_factory, rng, annotators, n_queries: int) -> None:
    with session_factory() as session:
        _assert_index_consistent(session)
        sentences = list(session.scalars(select(Annotation.sentence)))
        names = list(session.scalars(select(Clip.name)))
        for _ in range(n_queries):
            q = _query(rng, sentences or ["abc"], names)
            assert _searched(session, q, None) == _expected(session, q, None), q
            assert _searched(session, q, None) == _plain_scan(session, q), q
            for annotator in annotators:
                assert _searched(session, q, annotator) == _expected(session, q, annotator), (
                    q,
                    annotator,
                )


@pytest.fixture()
def clips_with_sentences(session_factory, settings, rng):
    clip_ids = [add_clip(session_factory, settings, "walk", seed=i).id for i in range(N_CLIPS)]
    annotators = [make_user(session_factory)[0].id for _ in range(2)]
    with session_factory() as session:
        for _ in range(60):
            session.add(
                Annotation(
                    clip_id=int(rng.choice(clip_ids)),
                    annotator_id=int(rng.choice(annotators)),
                    time_s=0.5,
                    subject="he",
                    sentence=_sentence(rng),
                )
            )
        session.commit()
    return clip_ids, annotators


def test_indexed_search_matches_plain_substring_rules(session_factory, clips_with_sentences, rng):
    _, annotators = clips_with_sentences
    _check_queries(session_factory, rng, annotators, n_queries=150)


def test_index_follows_insert_edit_and_delete(session_factory, clips_with_sentences, rng):
    clip_ids, annotators = clips_with_sentences
    with session_factory() as session:
        fresh = Annotation(
            clip_id=clip_ids[0],
            annotator_id=annotators[0],
            time_s=0.5,
            subject="he",
            sentence="Zebra%Quokka_ok",
        )
        session.add(fresh)
        session.commit()
        fresh_id = fresh.id
        assert clip_ids[0] in _searched(session, "zebra%quo", None)
    _check_queries(session_factory, rng, annotators, n_queries=30)

    with session_factory() as session:
        edited = session.get(Annotation, fresh_id)
        assert edited is not None
        edited.sentence = "Walrus only"
        for annotation in session.scalars(select(Annotation).limit(20)):
            annotation.sentence = _sentence(rng)
        session.commit()
        assert _searched(session, "zebra", None) == []
        assert _searched(session, "WALRUS", None) == [clip_ids[0]]
    _check_queries(session_factory, rng, annotators, n_queries=30)

    with session_factory() as session:
        session.execute(delete(Annotation).where(Annotation.id == fresh_id))
        ids = list(session.scalars(select(Annotation.id).limit(15)))
        session.execute(delete(Annotation).where(Annotation.id.in_(ids)))
        session.commit()
        assert _searched(session, "walrus", None) == []
    _check_queries(session_factory, rng, annotators, n_queries=30)

    with session_factory() as session:
        # A clip's deletion cascades to its sentences, and the index follows.
        session.execute(delete(Clip).where(Clip.id == clip_ids[1]))
        session.commit()
    _check_queries(session_factory, rng, annotators, n_queries=30)


def test_non_ascii_words_match_as_the_plain_scan_does(session_factory, clips_with_sentences):
    clip_ids, annotators = clips_with_sentences
    with session_factory() as session:
        for sentence in ("Élan vital «ça»", "élan again", "naïve ÇA"):
            session.add(
                Annotation(
                    clip_id=clip_ids[2],
                    annotator_id=annotators[0],
                    time_s=0.5,
                    subject="he",
                    sentence=sentence,
                )
            )
        session.commit()
        for q in ("élan", "ÉLAN", "Élan", "«ça»", "ÇA", "naïve", "ïve ça"):
            # SQLite's lower() folds ASCII only, PostgreSQL's every letter: either way the
            # index answers as the database's own plain scan does.
            assert _searched(session, q, None) == _plain_scan(session, q), q


def test_search_plan_uses_the_index(session_factory, clips_with_sentences):
    with session_factory() as session:
        dialect = session.get_bind().dialect.name
        filters = clip_library._search_filters("robot", None, fts=dialect == "sqlite")
        statement = select(Clip.id).where(*filters)
        compiled = statement.compile(
            dialect=session.get_bind().dialect, compile_kwargs={"literal_binds": True}
        )
        if dialect == "sqlite":
            plan = " ".join(
                str(r[-1]) for r in session.execute(text(f"EXPLAIN QUERY PLAN {compiled}"))
            )
            assert "VIRTUAL TABLE INDEX 0:M" in plan, plan  # MATCH, not a full scan
        else:
            # A few rows in a table earlier tests filled and emptied: plain scans off, so the
            # plan shows whether the trigram index can serve the search at all.
            session.execute(text("SET LOCAL enable_seqscan = off"))
            session.execute(text("SET LOCAL enable_indexscan = off"))
            plan = " ".join(r[0] for r in session.execute(text(f"EXPLAIN {compiled}")))
            assert search_index.PG_INDEX in plan, plan
