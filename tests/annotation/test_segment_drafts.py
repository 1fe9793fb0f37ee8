"""Segment drafts: the active model's timeline of a clip as proposed segments, accepted,
adjusted or rejected, each saved segment recording where it came from."""

from __future__ import annotations

import csv
import io

from sqlalchemy import select, update

from app.annotation.models import Annotation, SegmentDraftRejection
from app.clips.models import Clip
from tests.utils import make_user
from tests.utils.annotation import DRAFT_PIECES as PIECES
from tests.utils.clips import add_clip


def drafted(session_factory, settings, version: int = 4) -> Clip:
    clip = add_clip(session_factory, settings, duration_s=3.0)  # 30 fps
    with session_factory() as session:
        session.execute(
            update(Clip).where(Clip.id == clip.id).values(drafts=PIECES, uncertainty_model=version)
        )
        session.commit()
        return session.get(Clip, clip.id)


def sentence(session_factory, clip, user_id, time_s, text, status="pending") -> int:
    with session_factory() as session:
        annotation = Annotation(
            clip_id=clip.id,
            annotator_id=user_id,
            time_s=time_s,
            subject="a person",
            sentence=text,
            status=status,
        )
        session.add(annotation)
        session.commit()
        return annotation.id


def test_proposals_are_accepted_adjusted_or_rejected_and_say_so(client, session_factory, settings):
    clip = drafted(session_factory, settings)
    annotator, annotator_headers = make_user(session_factory, "annotator")
    _, headers = make_user(session_factory, "researcher")
    _, admin = make_user(session_factory, "admin")
    walking = sentence(session_factory, clip, annotator.id, 0.5, "A person walks forward.")
    sentence(session_factory, clip, annotator.id, 0.7, "A person is happy.", status="rejected")
    waving = sentence(session_factory, clip, annotator.id, 2.5, "A person waves both hands.")
    url = f"/api/v1/clips/{clip.id}/segment-drafts"
    assert client.get(url, headers=annotator_headers).status_code == 403

    proposals = client.get(url, headers=headers).json()
    assert [
        (p["start_frame"], p["end_frame"], p["sentence"], p["annotation_ids"]) for p in proposals
    ] == [
        (0, 45, "a person walks forward", [walking]),  # the rejected sentence is not suggested
        (45, 60, None, []),
        (60, clip.n_frames, "waving with both hands", [waving]),
    ]
    assert {p["model_version"] for p in proposals} == {4}

    def create(start_frame, end_frame, ids, draft):
        response = client.post(
            f"/api/v1/clips/{clip.id}/segments",
            json={
                "start_s": start_frame / clip.fps,
                "end_s": end_frame / clip.fps,
                "annotation_ids": ids,
                "draft": draft,
            },
            headers=headers,
        )
        assert response.status_code == 201, response.text
        return response.json()

    first, _, last = proposals
    bounds = ("model_version", "start_frame", "end_frame")
    accepted = create(0, 45, first["annotation_ids"], {k: first[k] for k in bounds})
    adjusted = create(62, clip.n_frames, last["annotation_ids"], {k: last[k] for k in bounds})
    drawn = create(46, 58, [], None)
    assert [(s["provenance"], s["draft_model"]) for s in (accepted, adjusted, drawn)] == [
        ("draft-accepted", 4),
        ("draft-adjusted", 4),
        ("drawn", None),
    ]
    # What is marked is proposed no more (the middle piece is mostly inside the drawn one).
    assert client.get(url, headers=headers).json() == []

    # Moving an accepted segment's bound makes it an adjusted one.
    moved = client.patch(
        f"/api/v1/segments/{accepted['id']}", json={"end_s": 44 / clip.fps}, headers=headers
    )
    assert moved.status_code == 200 and moved.json()["provenance"] == "draft-adjusted"

    # The export says where each segment came from.
    rows = list(
        csv.DictReader(io.StringIO(client.get("/api/v1/export/dataset.csv", headers=admin).text))
    )
    assert [(r["sentence"], r["segment_provenance"]) for r in rows] == [
        ("A person walks forward.", "draft-adjusted"),
        ("A person waves both hands.", "draft-adjusted"),
    ]


def test_a_rejected_proposal_is_not_proposed_again_by_that_model(client, session_factory, settings):
    clip = drafted(session_factory, settings)
    researcher, headers = make_user(session_factory, "researcher")
    url = f"/api/v1/clips/{clip.id}/segment-drafts"
    reject = f"{url}/rejections"
    body = {"model_version": 4, "start_frame": 45, "end_frame": 60}
    assert client.post(reject, json=body, headers=headers).status_code == 204
    assert [p["start_frame"] for p in client.get(url, headers=headers).json()] == [0, 60]

    for bad in (
        {**body, "model_version": 3},  # not the model that drafted the clip
        {**body, "end_frame": 61},  # not a proposed segment
    ):
        response = client.post(reject, json=bad, headers=headers)
        assert response.status_code == 409
        assert "proposes no segment" in response.json()["detail"]
    with session_factory() as session:
        rows = session.scalars(select(SegmentDraftRejection)).all()
        assert [(r.model_version, r.start_frame, r.rejected_by) for r in rows] == [
            (4, 45, researcher.id)
        ]

    # A newer model's proposals are its own: the same piece is proposed again.
    with session_factory() as session:
        session.execute(update(Clip).where(Clip.id == clip.id).values(uncertainty_model=5))
        session.commit()
    assert [p["start_frame"] for p in client.get(url, headers=headers).json()] == [0, 45, 60]
    # A clip the worker has not drafted proposes nothing.
    bare = add_clip(session_factory, settings, "wave", seed=2)
    assert client.get(f"/api/v1/clips/{bare.id}/segment-drafts", headers=headers).json() == []
    assert client.get("/api/v1/clips/999999/segment-drafts", headers=headers).status_code == 404


def test_proposals_can_come_least_sure_first(client, session_factory, settings):
    clip = drafted(session_factory, settings)
    _, headers = make_user(session_factory, "researcher")
    url = f"/api/v1/clips/{clip.id}/segment-drafts"

    def starts(**params):
        response = client.get(url, params=params, headers=headers)
        assert response.status_code == 200, response.text
        return [p["start_frame"] for p in response.json()]

    assert starts() == starts(order="time") == [0, 45, 60]
    # The piece with no sentence to show (no probability) first, then 0.4, then 0.8.
    assert starts(order="uncertain") == [45, 60, 0]
    bad = client.get(url, params={"order": "worst"}, headers=headers)
    assert bad.status_code == 422
