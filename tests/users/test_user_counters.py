"""Each user's sentence count (users.n_annotations) follows every write, on both databases."""

from __future__ import annotations

from sqlalchemy import delete, select, update

from app.annotation.models import Annotation
from app.clips.models import Clip
from app.users import counters
from app.users.models import User
from tests.utils import make_user
from tests.utils.clips import add_clip


def n_annotations(session_factory) -> dict[int, int]:
    with session_factory() as session:
        return dict(session.execute(select(User.id, User.n_annotations)).all())


def test_user_counts_follow_inserts_moves_and_deletes(session_factory, settings):
    clip = add_clip(session_factory, settings, duration_s=2.0)
    a, _ = make_user(session_factory, "annotator")
    b, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        assert counters.installed(session.connection()) == set(counters.TRIGGER_NAMES)
        rows = [
            Annotation(clip_id=clip.id, annotator_id=user.id, time_s=0.5, subject="he", sentence=s)
            for user, s in [(a, "he walks"), (a, "he runs"), (a, "he sits"), (b, "he jumps")]
        ]
        session.add_all(rows)
        session.commit()
        ids = [r.id for r in rows]
    assert n_annotations(session_factory) == {a.id: 3, b.id: 1}

    with session_factory() as session:  # a review or an edit changes no count; a move does
        session.execute(update(Annotation).where(Annotation.id == ids[0]).values(status="rejected"))
        session.execute(update(Annotation).where(Annotation.id == ids[1]).values(sentence="x y"))
        session.execute(update(Annotation).where(Annotation.id == ids[2]).values(annotator_id=b.id))
        session.commit()
    assert n_annotations(session_factory) == {a.id: 2, b.id: 2}

    with session_factory() as session:  # a deleted sentence, and a clip's cascade
        session.execute(delete(Annotation).where(Annotation.id == ids[0]))
        session.commit()
    assert n_annotations(session_factory) == {a.id: 1, b.id: 2}

    with session_factory() as session:  # recount puts spoilt counts back to the rows' truth
        session.execute(update(User).values(n_annotations=99))
        session.commit()
    assert n_annotations(session_factory) == {a.id: 99, b.id: 99}
    with session_factory() as session:
        counters.recount(session.connection())
        session.commit()
    assert n_annotations(session_factory) == {a.id: 1, b.id: 2}

    with session_factory() as session:
        session.execute(delete(Clip).where(Clip.id == clip.id))
        session.commit()
    assert n_annotations(session_factory) == {a.id: 0, b.id: 0}

    with session_factory() as session:  # deleting a user cascades without an error
        session.execute(delete(User).where(User.id == b.id))
        session.commit()
    assert n_annotations(session_factory) == {a.id: 0}
