"""Describe never shows an annotator another annotator's unreviewed sentence.

An annotator described a clip with ``k=20`` and got another annotator's pending sentence word for
word ("a person bows wearing a purple zebra hat"). Now the model records how many different
annotators wrote each meaning, and describe shows an annotator only meanings at least
``MOTIONSCRIBE_MIN_AUTHORS`` (default 2) wrote, none rejected, none made up by the search;
researchers and admins see everything, as before.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.annotation.models import Annotation, Segment
from app.clips import service as clip_service
from app.demo.synthetic import make_clip
from app.training.models import ModelVersion
from app.training.versions import load_active_model
from tests.utils import make_user
from tests.utils.training import train

pytestmark = pytest.mark.slow

PRIVATE = "a person walks wearing a purple zebra hat"
# What two annotators each wrote for every clip of the action (the crowd agreeing).
AGREED = {
    "walk": ["a person walks forward", "a person is walking"],
    "wave": ["a person waves a hand", "a person waves hello"],
    "squat": ["a person squats down", "a person does a squat"],
}


def _clip_with_sentences(session, settings, action, rng, author_id, sentences):
    """A synthetic clip of ``action``, one whole-clip segment linked to ``sentences``:
    (annotator id, text) pairs."""
    clip, _ = clip_service.create_from_upload(
        session=session,
        media_dir=settings.media_dir,
        filename=f"{action}.bvh",
        data=make_clip(action, rng=rng, duration_s=2.0).encode(),
        uploaded_by=author_id,
    )
    annotations = [
        Annotation(clip_id=clip.id, annotator_id=who, time_s=1.0, subject="a person", sentence=text)
        for who, text in sentences
    ]
    segment = Segment(clip_id=clip.id, start_frame=0, end_frame=clip.n_frames, author_id=author_id)
    segment.annotations = annotations
    session.add_all([*annotations, segment])
    session.commit()
    return annotations


def _describe(client, headers, rng, **fields):
    data = make_clip("walk", rng=np.random.default_rng(99), duration_s=2.0).encode()
    response = client.post(
        "/api/v1/describe",
        files={"file": ("walk.bvh", data)},
        data={"k": "20", **fields},
        headers=headers,
    )
    assert response.status_code == 200, response.text
    return response.json()


def _texts(description) -> list[str]:
    texts = [s["text"] for s in description["sentences"]]
    for piece in description.get("timeline") or []:
        texts += [s["text"] for s in piece["sentences"]]
    return texts


def test_annotators_see_only_what_several_annotators_wrote(client, session_factory, settings, rng):
    researcher, as_researcher = make_user(session_factory, "researcher")
    first, as_first = make_user(session_factory, "annotator")
    second, _ = make_user(session_factory, "annotator")
    loner, as_loner = make_user(session_factory, "annotator")
    with session_factory() as session:
        for action, texts in AGREED.items():
            for take in range(3):
                sentences = [(who.id, text) for who in (first, second) for text in texts]
                if action == "walk" and take == 0:
                    sentences.append((loner.id, PRIVATE))
                made = _clip_with_sentences(
                    session, settings, action, rng, researcher.id, sentences
                )
    train(session_factory, settings)
    with session_factory() as session:
        _, model = load_active_model(session=session, models_dir=settings.models_dir)
    counts = model.meta["meaning_authors"]
    assert counts[" ".join(model.describer.meaning(PRIVATE))] == 1
    assert counts[" ".join(model.describer.meaning("a person walks forward"))] == 2

    # Researchers see every meaning, the lone annotator's too.
    assert PRIVATE in _texts(_describe(client, as_researcher, rng, timeline="true"))
    # Annotators (the one who wrote it as well) see only what two or more wrote.
    agreed = {model.describer.meaning(t) for texts in AGREED.values() for t in texts}
    for headers in (as_first, as_loner):
        shown = _texts(_describe(client, headers, rng, timeline="true"))
        assert shown and PRIVATE not in shown
        assert all(model.describer.meaning(text) in agreed for text in shown), shown

    # A sentence rejected after the model was trained is not shown to annotators any more.
    with session_factory() as session:
        walked = session.query(Annotation).filter_by(sentence="a person walks forward").first()
        walked_meaning = model.describer.meaning(walked.sentence)
    review = client.post(
        f"/api/v1/annotations/{walked.id}/review",
        json={"verdict": "rejected", "reason": "not what the clip shows"},
        headers=as_researcher,
    )
    assert review.status_code == 200, review.text
    shown = _texts(_describe(client, as_first, rng))
    assert shown and walked_meaning not in {model.describer.meaning(t) for t in shown}
    assert "a person walks forward" in _texts(_describe(client, as_researcher, rng))
    del made


def test_a_model_without_author_counts_shows_annotators_nothing(
    client, session_factory, settings, rng
):
    """A model file from before the counts: nothing is known to be agreed, so nothing shows."""
    researcher, as_researcher = make_user(session_factory, "researcher")
    annotator, as_annotator = make_user(session_factory, "annotator")
    with session_factory() as session:
        for action, texts in AGREED.items():
            for _ in range(2):
                _clip_with_sentences(
                    session,
                    settings,
                    action,
                    rng,
                    researcher.id,
                    [(annotator.id, t) for t in texts],
                )
    train(session_factory, settings)
    with session_factory() as session:
        version, model = load_active_model(session=session, models_dir=settings.models_dir)
        assert isinstance(version, ModelVersion)
    model.meta.pop("meaning_authors")  # the cached model, as an old file would load
    assert _describe(client, as_annotator, rng)["sentences"] == []
    assert _describe(client, as_researcher, rng)["sentences"]
