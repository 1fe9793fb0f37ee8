"""Model drafts: the draft at a task's time, the provenance each sentence records, and what
training, exports and agreement statistics make of it."""

from __future__ import annotations

import csv
import io

import pytest
from sqlalchemy import select, update

from app.annotation import task_settings
from app.annotation.drafts import draft_at, provenance_of
from app.annotation.models import Annotation, Segment, TaskSettings
from app.clips.models import Clip
from app.training import run_dataset
from app.training.dataset import read_pairs
from tests.utils import make_user
from tests.utils.annotation import DRAFT_PIECES as PIECES
from tests.utils.clips import add_clip


def test_the_draft_is_the_piece_at_the_time_with_the_tasks_subject():
    first = draft_at(PIECES, 0.7, "she")
    assert first is not None
    assert (first.sentence, first.probability, first.start_s, first.end_s) == (
        "She walks forward.",
        0.8,
        0.0,
        1.5,
    )
    assert draft_at(PIECES, 0.0, None).sentence == "A person walks forward."
    assert draft_at(PIECES, 1.7, "he") is None  # the model has no sentence annotators may see
    # No subject to replace: the sentence stays as the model says it; the clip's end is its own.
    assert draft_at(PIECES, 3.0, "he").sentence == "Waving with both hands."
    assert draft_at(None, 1.0, "he") is None and draft_at([], 1.0, "he") is None


@pytest.mark.parametrize(
    ("sentence", "started", "own", "expected"),
    [
        ("A person walks forward.", False, None, "draft-accepted"),
        ("a person  walks forward", True, None, "draft-accepted"),  # case, spaces, full stop
        ("A person walks forward quickly.", True, None, "draft-edited"),
        ("A person strolls ahead.", False, None, "typed"),  # seen in "always", not taken
        # after-typing: one's own sentence kept, or the same words as the model's written first
        ("A person strolls ahead.", False, "A person strolls ahead.", "typed"),
        ("A person walks forward.", False, "a person walks forward", "typed"),
        ("A person walks forward.", False, "A person strolls ahead.", "draft-accepted"),
        ("A person strolls ahead, then stops.", False, "A person strolls ahead.", "draft-edited"),
    ],
)
def test_provenance_rules(sentence, started, own, expected):
    assert (
        provenance_of(
            sentence,
            draft="A person walks forward.",
            started_from_draft=started,
            own_sentence=own,
        )
        == expected
    )
    assert provenance_of(sentence, draft=None, started_from_draft=False, own_sentence=own) == (
        "typed"
    )


def set_draft_mode(session_factory, mode: str) -> None:
    with session_factory() as session:
        session.add(TaskSettings(strategy="least-annotated", coverage_floor=2, draft_mode=mode))
        session.commit()
    task_settings.clear_cache()


def drafted_clip(session_factory, settings, version: int = 7) -> Clip:
    clip = add_clip(session_factory, settings, duration_s=3.0)
    with session_factory() as session:
        session.execute(
            update(Clip)
            .where(Clip.id == clip.id)
            .values(drafts=PIECES, uncertainty_model=version, uncertainty=0.2)
        )
        session.commit()
    return clip


def test_the_draft_endpoint_follows_the_admins_mode(client, session_factory, settings):
    clip = drafted_clip(session_factory, settings)
    bare = add_clip(session_factory, settings, "wave", seed=1, duration_s=3.0)
    _, headers = make_user(session_factory, "annotator")
    url = f"/api/v1/clips/{clip.id}/draft"

    response = client.get(url, params={"time_s": 0.5}, headers=headers)
    assert response.status_code == 409
    assert "drafts are off" in response.json()["detail"]
    assert client.get("/api/v1/tasks/next", headers=headers).json()["draft_mode"] == "off"

    set_draft_mode(session_factory, "after-typing")
    assert client.get("/api/v1/tasks/next", headers=headers).json()["draft_mode"] == "after-typing"
    response = client.get(url, params={"time_s": 0.5, "subject": "he"}, headers=headers)
    assert response.status_code == 200, response.text
    assert response.json() == {
        "sentence": "He walks forward.",
        "probability": 0.8,
        "start_s": 0.0,
        "end_s": 1.5,
        "model_version": 7,
        "mode": "after-typing",
    }
    for params, status, words in [
        ({"time_s": 1.7}, 404, "no model draft at 1.7 s"),
        ({"time_s": 9.0}, 422, "outside clip"),
    ]:
        response = client.get(url, params=params, headers=headers)
        assert response.status_code == status and words in response.json()["detail"]
    response = client.get(f"/api/v1/clips/{bare.id}/draft", params={"time_s": 1}, headers=headers)
    assert response.status_code == 404
    assert client.get(url, params={"time_s": 1}).status_code == 401


def post(client, headers, clip_id, sentence, draft=None):
    body = {"time_s": 0.5, "subject": "a person", "sentence": sentence}
    if draft is not None:
        body["draft"] = draft
    response = client.post(f"/api/v1/clips/{clip_id}/annotations", json=body, headers=headers)
    assert response.status_code == 201, response.text
    return response.json()


def test_each_sentence_records_its_provenance_and_an_edit_updates_it(
    client, session_factory, settings
):
    clip = drafted_clip(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    draft = {"sentence": "A person walks forward.", "model_version": 7}
    typed = post(client, headers, clip.id, "A person strolls slowly ahead.")
    accepted = post(
        client, headers, clip.id, "A person walks forward.", {**draft, "started_from_draft": True}
    )
    edited = post(
        client,
        headers,
        clip.id,
        "A person walks forward and stops.",
        {**draft, "started_from_draft": True},
    )
    seen = post(client, headers, clip.id, "Someone marches on the spot.", draft)
    assert [(a["provenance"], a["draft_model"]) for a in (typed, accepted, edited, seen)] == [
        ("typed", None),
        ("draft-accepted", 7),
        ("draft-edited", 7),
        ("typed", 7),
    ]
    # The author rewrites the accepted draft: it is an edited draft now.
    response = client.patch(
        f"/api/v1/annotations/{accepted['id']}",
        json={"sentence": "A person walks forward, then turns."},
        headers=headers,
    )
    assert response.status_code == 200 and response.json()["provenance"] == "draft-edited"
    with session_factory() as session:
        stored = session.get(Annotation, accepted["id"])
        assert (stored.provenance, stored.draft_model) == ("draft-edited", 7)
    # A draft that is not one: refused with a message, nothing stored.
    response = client.post(
        f"/api/v1/clips/{clip.id}/annotations",
        json={"time_s": 0.5, "subject": "a person", "sentence": "A person walks.", "draft": {}},
        headers=headers,
    )
    assert response.status_code == 422
    with session_factory() as session:
        assert len(session.scalars(select(Annotation)).all()) == 4


def segment_with(session_factory, clip, rows) -> None:
    """One whole-clip segment linked to sentences (annotator id, sentence, provenance)."""
    with session_factory() as session:
        annotations = [
            Annotation(
                clip_id=clip.id,
                annotator_id=user_id,
                time_s=0.5,
                subject="a person",
                sentence=sentence,
                provenance=provenance,
                draft_model=None if provenance == "typed" else 3,
            )
            for user_id, sentence, provenance in rows
        ]
        segment = Segment(clip_id=clip.id, start_frame=0, end_frame=clip.n_frames)
        segment.annotations = annotations
        session.add_all([*annotations, segment])
        session.commit()


def test_training_counts_accepted_drafts_by_policy_and_exports_carry_provenance(
    client, session_factory, settings, tmp_path
):
    users = [make_user(session_factory, "annotator", name=f"a{i}")[0].id for i in range(3)]
    _, admin = make_user(session_factory, "admin")
    walk = add_clip(session_factory, settings, duration_s=2.0)
    wave = add_clip(session_factory, settings, "wave", seed=1, duration_s=2.0)
    segment_with(
        session_factory,
        walk,
        [
            (users[0], "A person walks forward.", "typed"),
            (users[1], "A person walks ahead.", "draft-accepted"),
            (users[2], "A person walks ahead.", "draft-accepted"),
            (users[2], "A person walks ahead briskly.", "draft-edited"),
        ],
    )
    # A segment whose only sentence is an accepted draft is not learnt from at all by default.
    segment_with(session_factory, wave, [(users[0], "A person waves a hand.", "draft-accepted")])

    def learnt(drafts: str) -> list[list[tuple[str, str]]]:
        with session_factory() as session:
            data = run_dataset.gather_dataset(
                session=session, media_dir=settings.media_dir, drafts=drafts
            )
        return [list(zip(s.sentences, s.annotators, strict=True)) for s in data.segments]

    assert learnt("exclude") == [
        [("A person walks forward.", "a0"), ("A person walks ahead briskly.", "a2")]
    ]
    assert learnt("once") == [
        [
            ("A person walks forward.", "a0"),
            ("A person walks ahead.", "model-v3"),
            ("A person walks ahead briskly.", "a2"),
        ],
        [("A person waves a hand.", "model-v3")],
    ]
    assert [len(s) for s in learnt("include")] == [4, 1]

    response = client.get("/api/v1/export/dataset.csv", headers=admin)
    assert response.status_code == 200, response.text
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert [(r["provenance"], r["draft_model"]) for r in rows] == [
        ("typed", ""),
        ("draft-accepted", "3"),
        ("draft-accepted", "3"),
        ("draft-edited", "3"),
        ("draft-accepted", "3"),
    ]
    # The export reads back as training reads the database.
    exported = tmp_path / "pairs.csv"
    exported.write_text(response.text, encoding="utf-8")
    for drafts in ("exclude", "once", "include"):
        from_file = read_pairs(exported, drafts=drafts)
        assert [s.sentences for s in from_file] == [
            [text for text, _ in segment] for segment in learnt(drafts)
        ]

    # Agreement, split by where the pair's sentences came from.
    stats = client.get("/api/v1/stats", headers=admin).json()["agreement"]
    kinds = {row["provenance"]: row["n_pairs"] for row in stats["by_provenance"]}
    # Pairs of different authors: a0-a1, a0-a2, a1-a2 (twice) hold an accepted draft, a0 with
    # a2's edited one an edited draft; a typed pair needs two typed sentences.
    assert kinds == {"draft-accepted": 4, "draft-edited": 1}
