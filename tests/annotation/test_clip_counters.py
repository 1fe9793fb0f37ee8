"""The per-clip counts the task choice orders by follow every write, on both databases."""

from __future__ import annotations

from sqlalchemy import delete, select, update

from app.annotation import clip_counters as counters
from app.annotation.models import Annotation
from app.annotation.task_scoring import need_score
from app.clips.models import Clip
from app.users.models import User
from tests.utils import make_user
from tests.utils.clips import add_clip


def counts(session_factory, clip_id):
    with session_factory() as session:
        clip = session.get(Clip, clip_id)
        return clip.n_annotations, clip.n_usable_annotations, clip.need, clip.annotations_rev


def test_clip_counts_follow_inserts_reviews_edits_and_deletes(session_factory, settings):
    clip = add_clip(session_factory, settings, duration_s=2.0)
    other = add_clip(session_factory, settings, seed=1, duration_s=0.5)
    a, _ = make_user(session_factory, "annotator")
    b, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        assert counters.installed(session.connection()) == set(counters.TRIGGER_NAMES)
        rows = [
            Annotation(clip_id=clip.id, annotator_id=user.id, time_s=0.5, subject="he", sentence=s)
            for user, s in [(a, "he walks"), (a, "he runs"), (b, "he sits"), (b, "he jumps")]
        ]
        session.add_all(rows)
        session.commit()
        ids = [r.id for r in rows]
    assert counts(session_factory, clip.id)[:3] == (4, 4, need_score(4, clip.duration_s))
    rev = counts(session_factory, clip.id)[3]

    with session_factory() as session:  # a rejection, then a move to the other clip
        session.execute(update(Annotation).where(Annotation.id == ids[0]).values(status="rejected"))
        session.execute(update(Annotation).where(Annotation.id == ids[1]).values(clip_id=other.id))
        session.commit()
    n, usable, need, new_rev = counts(session_factory, clip.id)
    assert (n, usable, need) == (3, 2, need_score(2, clip.duration_s)) and new_rev > rev
    assert counts(session_factory, other.id)[:3] == (1, 1, need_score(1, other.duration_s))

    with session_factory() as session:  # an edit changes no count but the revision
        session.execute(update(Annotation).where(Annotation.id == ids[2]).values(sentence="x y"))
        session.commit()
    assert (
        counts(session_factory, clip.id)[:3] == (3, 2, need)
        and counts(session_factory, clip.id)[3] > new_rev
    )

    with session_factory() as session:  # deleting a user cascades to their sentences
        session.execute(delete(User).where(User.id == b.id))
        session.commit()
    assert counts(session_factory, clip.id)[:3] == (1, 0, 1.0)

    with session_factory() as session:  # recount puts spoilt counts back to the rows' truth
        before = session.execute(select(Clip.id, Clip.n_annotations, Clip.need)).all()
        session.execute(update(Clip).values(n_annotations=99, n_usable_annotations=99, need=0.0))
        session.commit()
        assert {
            n for _, n, _ in session.execute(select(Clip.id, Clip.n_annotations, Clip.need))
        } == {99}
        counters.recount(session.connection())
        session.commit()
        assert sorted(session.execute(select(Clip.id, Clip.n_annotations, Clip.need))) == sorted(
            before
        )
        session.execute(delete(Clip).where(Clip.id == other.id))  # cascades without an error
        session.commit()
