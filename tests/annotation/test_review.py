"""Review over HTTP: verdicts with reasons, listing by status, bulk review, and rejected
sentences kept out of training and exports."""

from __future__ import annotations

import csv
import io

from sqlalchemy import select

from app.annotation.models import Annotation, Segment
from app.annotation.pair_rows import list_pairs
from app.training.runs import count_pairs
from tests.utils import make_user
from tests.utils.annotation import post_annotation
from tests.utils.clips import add_clip

SENTENCES = [
    "a person walks forward slowly",
    "someone walks ahead at an easy pace",
    "the man strolls forward calmly",
]


def _review(client, headers, annotation_id, verdict, reason=None):
    return client.post(
        f"/api/v1/annotations/{annotation_id}/review",
        json={"verdict": verdict, "reason": reason},
        headers=headers,
    )


def _three_sentences(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    ann, ann_headers = make_user(session_factory, "annotator")
    ids = []
    for i, sentence in enumerate(SENTENCES):
        response = post_annotation(client, ann_headers, clip.id, time_s=0.2 + i, sentence=sentence)
        assert response.status_code == 201, response.text
        ids.append(response.json()["id"])
    return clip, ann, ann_headers, ids


def test_review_annotation_rejects_with_reason_and_edit_makes_it_pending(
    client, session_factory, settings
):
    clip, ann, ann_headers, ids = _three_sentences(client, session_factory, settings)
    _, researcher = make_user(session_factory, "researcher")

    assert post_annotation(client, ann_headers, clip.id).json()["status"] == "pending"
    # Annotators may not review, not even their own; a rejection needs a reason.
    assert _review(client, ann_headers, ids[0], "approved").status_code == 403
    response = _review(client, researcher, ids[0], "rejected", "   ")
    assert response.status_code == 422
    assert "reason" in response.json()["detail"]
    assert _review(client, researcher, ids[0], "maybe").status_code == 422
    assert _review(client, researcher, 99999, "approved").status_code == 404

    response = _review(client, researcher, ids[0], "rejected", "  the clip shows a jump ")
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["status"] == "rejected" and body["review_reason"] == "the clip shows a jump"
    assert body["reviewed_at"] is not None
    assert _review(client, researcher, ids[1], "approved").json()["status"] == "approved"

    # The author sees the rejected sentence with its reason, and only their own.
    mine = client.get("/api/v1/annotations?status=rejected", headers=ann_headers)
    assert mine.status_code == 200
    assert [(a["id"], a["review_reason"]) for a in mine.json()] == [
        (ids[0], "the clip shows a jump")
    ]
    assert mine.json()[0]["clip_name"] == clip.name
    other, other_headers = make_user(session_factory, "annotator")
    assert client.get("/api/v1/annotations?status=rejected", headers=other_headers).json() == []
    response = client.get(f"/api/v1/annotations?annotator={ann.name}", headers=other_headers)
    assert response.status_code == 403

    # Fixing the sentence makes it pending again; so does editing an approved one.
    response = client.patch(
        f"/api/v1/annotations/{ids[0]}",
        json={"sentence": "a person jumps up with both feet"},
        headers=ann_headers,
    )
    assert response.status_code == 200
    assert response.json()["status"] == "pending" and response.json()["review_reason"] is None
    response = client.patch(
        f"/api/v1/annotations/{ids[1]}", json={"time_s": 0.9}, headers=ann_headers
    )
    assert response.json()["status"] == "pending"
    # An edit that changes nothing keeps the verdict.
    _review(client, researcher, ids[2], "approved")
    response = client.patch(
        f"/api/v1/annotations/{ids[2]}", json={"sentence": SENTENCES[2]}, headers=ann_headers
    )
    assert response.json()["status"] == "approved"


def test_every_verdict_undo_edit_and_fix_is_kept_and_a_verdict_can_be_undone(
    client, session_factory, settings
):
    """Issue 19 item 9: a verdict can be changed or undone; the history keeps every step."""
    clip, ann, ann_headers, ids = _three_sentences(client, session_factory, settings)
    rita, researcher = make_user(session_factory, "researcher", name="rita")
    url = f"/api/v1/annotations/{ids[0]}"
    assert client.get(f"{url}/history", headers=researcher).json() == []

    _review(client, researcher, ids[0], "approved")
    _review(client, researcher, ids[0], "rejected", "it is a jump, not a walk")  # changed
    fixed = client.patch(url, json={"sentence": "a person jumps forward"}, headers=ann_headers)
    assert fixed.json()["status"] == "pending"
    _review(client, researcher, ids[0], "approved", "fine now")
    undone = client.delete(f"{url}/review", headers=researcher)
    assert undone.status_code == 200, undone.text
    assert undone.json()["status"] == "pending" and undone.json()["review_reason"] is None
    again = client.delete(f"{url}/review", headers=researcher)
    assert again.status_code == 409 and "no verdict to undo" in again.json()["detail"]
    assert client.delete(f"{url}/review", headers=ann_headers).status_code == 403
    _, admin = make_user(session_factory, "admin", name="adam")
    client.patch(url, json={"sentence": "a person leaps forward"}, headers=admin)

    history = client.get(f"{url}/history", headers=researcher)
    assert history.status_code == 200
    steps = [
        (e["kind"], e["actor"], e["old_status"], e["new_status"], e["reason"])
        for e in history.json()
    ]
    assert steps == [
        ("approved", "rita", "pending", "approved", None),
        ("rejected", "rita", "approved", "rejected", "it is a jump, not a walk"),
        ("fixed", ann.name, "rejected", "pending", None),
        ("approved", "rita", "pending", "approved", "fine now"),
        ("verdict-undone", "rita", "approved", "pending", "fine now"),
        ("edited", "adam", "pending", "pending", None),
    ]
    texts = [(e["old_sentence"], e["new_sentence"]) for e in history.json()]
    assert texts[2] == (SENTENCES[0], "a person jumps forward")
    assert texts[5] == ("a person jumps forward", "a person leaps forward")
    assert all(e["created_at"].endswith(("Z", "+00:00")) for e in history.json())
    # The author reads their sentence's history; other annotators may not.
    assert client.get(f"{url}/history", headers=ann_headers).status_code == 200
    _, stranger = make_user(session_factory, "annotator")
    assert client.get(f"{url}/history", headers=stranger).status_code == 403
    assert client.get("/api/v1/annotations/99999/history", headers=researcher).status_code == 404
    # Bulk verdicts are in the history too, one entry a sentence.
    bulk = client.post(
        "/api/v1/annotations/bulk-review",
        json={"verdict": "approved", "annotation_ids": ids[1:]},
        headers=researcher,
    )
    assert bulk.status_code == 200, bulk.text
    for i in ids[1:]:
        (entry,) = client.get(f"/api/v1/annotations/{i}/history", headers=researcher).json()
        assert (entry["kind"], entry["old_status"], entry["actor"]) == (
            "approved",
            "pending",
            "rita",
        )
    assert rita.name == "rita" and clip.id


def test_read_annotations_filters_by_status_annotator_and_counts(client, session_factory, settings):
    clip, ann, _, ids = _three_sentences(client, session_factory, settings)
    _, researcher = make_user(session_factory, "researcher")
    _review(client, researcher, ids[1], "rejected", "not what happens")

    response = client.get("/api/v1/annotations?status=pending&limit=1", headers=researcher)
    assert response.status_code == 200
    assert response.headers["X-Total-Count"] == "2"
    assert [a["id"] for a in response.json()] == [ids[0]]
    response = client.get(
        f"/api/v1/annotations?annotator={ann.name}&clip_id={clip.id}", headers=researcher
    )
    assert [a["status"] for a in response.json()] == ["pending", "rejected", "pending"]
    response = client.get("/api/v1/annotations?status=done", headers=researcher)
    assert response.status_code == 422 and "pending" in response.json()["detail"]
    response = client.get("/api/v1/annotations?flag=sloppy", headers=researcher)
    assert response.status_code == 422 and "low agreement" in response.json()["detail"]

    summary = client.get("/api/v1/review/summary", headers=researcher).json()
    assert summary["counts"] == {"approved": 0, "pending": 2, "rejected": 1}
    assert summary["flagged"] == []


def test_bulk_review_by_ids_annotator_and_agreement_flag(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    _, researcher = make_user(session_factory, "researcher")
    names = ["ann-a", "ann-b", "ann-c", "ann-odd"]
    users = {name: make_user(session_factory, "annotator", name=name) for name in names}
    agreeing = "a person walks forward with long steps"
    # Four segments; on each the first three annotators agree, the fourth writes nonsense.
    with session_factory() as session:
        for k in range(4):
            annotations = [
                Annotation(
                    clip_id=clip.id,
                    annotator_id=users[name][0].id,
                    time_s=0.1 * k,
                    subject="a person",
                    sentence=agreeing if name != "ann-odd" else f"blue {k} sky over green hills",
                )
                for name in names
            ]
            session.add(
                Segment(clip_id=clip.id, start_frame=k, end_frame=k + 5, annotations=annotations)
            )
        session.commit()
        ids = {
            name: list(
                session.scalars(
                    select(Annotation.id)
                    .where(Annotation.annotator_id == users[name][0].id)
                    .order_by(Annotation.id)
                )
            )
            for name in names
        }
    summary = client.get("/api/v1/review/summary", headers=researcher).json()
    assert summary["flagged"] == [
        {"annotator": "ann-odd", "flags": ["low agreement"], "n_pending": 4}
    ]
    flagged = client.get("/api/v1/annotations?flag=low agreement", headers=researcher).json()
    assert [a["id"] for a in flagged] == ids["ann-odd"]
    assert flagged[0]["annotator_flags"] == ["low agreement"]

    url = "/api/v1/annotations/bulk-review"
    # Nothing chosen, unknown ids, an unknown user: refused, and nothing changes.
    assert client.post(url, json={"verdict": "approved"}, headers=researcher).status_code == 422
    response = client.post(
        url,
        json={"verdict": "approved", "annotation_ids": [ids["ann-a"][0], 9999]},
        headers=researcher,
    )
    assert response.status_code == 422 and "9999" in response.json()["detail"]
    response = client.post(
        url, json={"verdict": "approved", "annotator": "nobody"}, headers=researcher
    )
    assert response.status_code == 404
    response = client.post(
        url, json={"verdict": "rejected", "flag": "low agreement"}, headers=researcher
    )
    assert response.status_code == 422 and "reason" in response.json()["detail"]
    with session_factory() as session:
        assert set(session.scalars(select(Annotation.status))) == {"pending"}
    _, annotator = make_user(session_factory, "annotator")
    response = client.post(
        url, json={"verdict": "approved", "annotator": "ann-a"}, headers=annotator
    )
    assert response.status_code == 403

    response = client.post(
        url,
        json={
            "verdict": "rejected",
            "reason": "does not describe the motion",
            "flag": "low agreement",
        },
        headers=researcher,
    )
    assert response.status_code == 200, response.text
    assert response.json() == {
        "verdict": "rejected",
        "n_matched": 4,
        "n_changed": 4,
        "annotation_ids": ids["ann-odd"],
    }
    response = client.post(
        url, json={"verdict": "approved", "annotator": "ann-a"}, headers=researcher
    )
    assert response.json()["n_matched"] == 4
    response = client.post(
        url,
        json={"verdict": "approved", "annotation_ids": ids["ann-b"][:2] + ids["ann-a"][:1]},
        headers=researcher,
    )
    # Only pending ones by default: ann-a's are approved already.
    assert response.json()["annotation_ids"] == ids["ann-b"][:2]
    response = client.post(
        url,
        json={"verdict": "approved", "annotation_ids": ids["ann-a"][:1], "status": None},
        headers=researcher,
    )
    assert response.json() == {
        "verdict": "approved",
        "n_matched": 1,
        "n_changed": 0,
        "annotation_ids": ids["ann-a"][:1],
    }
    counts = client.get("/api/v1/review/summary", headers=researcher).json()
    assert counts["counts"] == {"approved": 6, "pending": 6, "rejected": 4}
    # Once the odd annotator's sentences are rejected they no longer count for agreement.
    assert counts["flagged"] == []


def test_rejected_sentences_stay_out_of_training_and_exports(client, session_factory, settings):
    clip, _, _, ids = _three_sentences(client, session_factory, settings)
    _, researcher = make_user(session_factory, "researcher")
    _, admin = make_user(session_factory, "admin")
    response = client.post(
        f"/api/v1/clips/{clip.id}/segments",
        json={"start_s": 0.0, "end_s": clip.duration_s, "annotation_ids": ids},
        headers=researcher,
    )
    assert response.status_code == 201
    _review(client, researcher, ids[1], "rejected", "wrong motion")
    _review(client, researcher, ids[2], "approved")

    with session_factory() as session:
        assert [r.annotation_id for r in list_pairs(session=session)] == [ids[0], ids[2]]
        assert count_pairs(session=session) == 2

    def exported(query=""):
        response = client.get(f"/api/v1/export/dataset.csv{query}", headers=admin)
        assert response.status_code == 200, response.text
        return [
            (int(r["annotation_id"]), r["status"])
            for r in csv.DictReader(io.StringIO(response.text))
        ]

    assert exported() == [(ids[0], "pending"), (ids[2], "approved")]
    assert exported("?status=rejected") == [(ids[1], "rejected")]
    assert exported("?status=approved,pending") == [(ids[0], "pending"), (ids[2], "approved")]
    assert [i for i, _ in exported("?status=all")] == ids
    response = client.get("/api/v1/export/dataset.csv?status=bad", headers=admin)
    assert response.status_code == 422 and "bad" in response.json()["detail"]
    for url in ("/api/v1/export/humanml3d.zip", "/api/v1/export/kit.zip"):
        import zipfile

        archive = zipfile.ZipFile(io.BytesIO(client.get(url, headers=admin).content))
        text = "".join(
            archive.read(n).decode() for n in archive.namelist() if not n.endswith("README.txt")
        )
        assert SENTENCES[0] in text and SENTENCES[1] not in text, url


def test_the_review_queue_shows_where_each_sentence_came_from(client, session_factory, settings):
    """A sentence accepted from a model draft says so in the review queue as it does everywhere
    (the queue once built its items field by field and left provenance out: always 'typed')."""
    clip = add_clip(session_factory, settings, "walk", seed=3)
    writer, writer_headers = make_user(session_factory, "annotator")
    _, researcher = make_user(session_factory, "researcher")
    typed = post_annotation(client, writer_headers, clip.id, sentence="a person walks forward")
    with session_factory() as session:
        session.add(
            Annotation(
                clip_id=clip.id,
                annotator_id=writer.id,
                time_s=0.5,
                subject="a person",
                sentence="A person walks.",
                provenance="draft-accepted",
                draft_model=4,
            )
        )
        session.commit()
    listed = client.get("/api/v1/annotations", headers=researcher)
    assert listed.status_code == 200
    by_text = {item["sentence"]: item for item in listed.json()}
    assert by_text["A person walks."]["provenance"] == "draft-accepted"
    assert by_text["A person walks."]["draft_model"] == 4
    assert by_text["a person walks forward"]["provenance"] == "typed"
    assert typed.status_code == 201
