"""Annotations over HTTP: create with checks, own-only access, edits, deletes, racing writers."""

from __future__ import annotations

import threading

from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.annotation.models import Annotation
from tests.utils import make_user
from tests.utils.annotation import post_annotation
from tests.utils.clips import add_clip


def test_create_annotation_stores_sentence_as_typed(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    user, headers = make_user(session_factory, "annotator")
    typed = '  A person walks "forward" &\tthen  stops < 2 m. '
    response = post_annotation(
        client, headers, clip.id, time_s=1.25, subject=" he ", sentence=typed
    )
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["sentence"] == 'A person walks "forward" & then stops < 2 m.'
    assert body["subject"] == "he" and body["time_s"] == 1.25
    assert body["annotator"] == user.name and body["annotator_id"] == user.id
    with session_factory() as session:
        stored = session.get(Annotation, body["id"])
        assert stored.sentence == body["sentence"]


def test_create_annotation_rejects_bad_sentence_with_message(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    response = post_annotation(client, headers, clip.id, sentence="walk walk walk")
    assert response.status_code == 422
    assert response.json() == {
        "detail": "sentence rejected: the sentence uses 1 distinct word; use at least 3 "
        "different words",
        # Each problem on its own too, for forms to list (main.py's AppError handler).
        "problems": ["the sentence uses 1 distinct word; use at least 3 different words"],
    }
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Annotation)) == 0


def test_create_annotation_rejects_time_outside_clip(client, session_factory, settings):
    clip = add_clip(session_factory, settings, duration_s=2.0)
    _, headers = make_user(session_factory, "annotator")
    assert post_annotation(client, headers, clip.id, time_s=clip.duration_s).status_code == 201
    for bad in (-0.1, clip.duration_s + 0.01):
        response = post_annotation(client, headers, clip.id, time_s=bad)
        assert response.status_code == 422
        assert response.json()["detail"] == (
            f"time_s {bad!r} is outside clip {clip.id}: give a time between 0 and "
            f"{clip.duration_s:g} s"
        )


def test_create_annotation_rejects_bad_subject(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    response = post_annotation(client, headers, clip.id, subject="x" * 65)
    assert response.status_code == 422
    assert response.json()["detail"] == "subject has 65 characters; shorten it to at most 64"
    # Free text, not only the configured words.
    assert post_annotation(client, headers, clip.id, subject="the dancer").status_code == 201


def test_create_annotation_unknown_clip_not_found(client, session_factory):
    _, headers = make_user(session_factory, "annotator")
    response = post_annotation(client, headers, 999)
    assert response.status_code == 404 and response.json() == {"detail": "clip 999 not found"}


def test_create_annotation_needs_sign_in(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    assert post_annotation(client, {}, clip.id).status_code == 401


def test_create_annotation_rate_limited_except_admin(session_factory, settings, app):
    app.state.rate_limiter.reset()
    settings.annotations_per_minute = 2
    clip = add_clip(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    _, admin_headers = make_user(session_factory, "admin")
    with TestClient(app) as client:
        assert post_annotation(client, headers, clip.id).status_code == 201
        assert post_annotation(client, headers, clip.id).status_code == 201
        refused = post_annotation(client, headers, clip.id)
        assert refused.status_code == 429, refused.text
        assert "at most 2 per minute" in refused.json()["detail"]
        for _ in range(5):
            assert post_annotation(client, admin_headers, clip.id).status_code == 201


def test_read_annotations_annotator_sees_only_own(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    alice, alice_h = make_user(session_factory, "annotator")
    bob, bob_h = make_user(session_factory, "annotator")
    _, researcher_h = make_user(session_factory, "researcher")
    mine = post_annotation(client, alice_h, clip.id).json()["id"]
    theirs = post_annotation(client, bob_h, clip.id, sentence="Someone waves a hand.").json()["id"]

    listed = client.get(f"/api/v1/clips/{clip.id}/annotations", headers=alice_h).json()
    assert [a["id"] for a in listed] == [mine]
    forbidden = client.get(
        f"/api/v1/clips/{clip.id}/annotations", params={"annotator": bob.name}, headers=alice_h
    )
    assert forbidden.status_code == 403

    everyone = client.get(f"/api/v1/clips/{clip.id}/annotations", headers=researcher_h).json()
    assert [a["id"] for a in everyone] == [mine, theirs]
    only_bob = client.get(
        f"/api/v1/clips/{clip.id}/annotations",
        params={"annotator": bob.name},
        headers=researcher_h,
    ).json()
    assert [a["id"] for a in only_bob] == [theirs]

    assert client.get(f"/api/v1/annotations/{mine}", headers=alice_h).status_code == 200
    other = client.get(f"/api/v1/annotations/{theirs}", headers=alice_h)
    assert other.status_code == 403 and "Someone" not in other.text
    assert client.get(f"/api/v1/annotations/{theirs}", headers=researcher_h).status_code == 200


def test_update_annotation_own_only_and_rechecked(client, session_factory, settings):
    clip = add_clip(session_factory, settings, duration_s=3.0)
    _, alice_h = make_user(session_factory, "annotator")
    _, bob_h = make_user(session_factory, "annotator")
    _, researcher_h = make_user(session_factory, "researcher")
    _, admin_h = make_user(session_factory, "admin")
    annotation_id = post_annotation(client, alice_h, clip.id).json()["id"]
    url = f"/api/v1/annotations/{annotation_id}"

    for headers in (bob_h, researcher_h):
        response = client.patch(url, json={"sentence": "Someone jumps up high."}, headers=headers)
        assert response.status_code == 403
        assert response.json() == {
            "detail": f"annotation {annotation_id} belongs to another annotator; you may "
            "change only your own"
        }
    bad = client.patch(url, json={"sentence": "jump!!!"}, headers=alice_h)
    assert bad.status_code == 422 and bad.json()["detail"].startswith("sentence rejected: ")
    late = client.patch(url, json={"time_s": 3.5}, headers=alice_h)
    assert late.status_code == 422

    changed = client.patch(
        url, json={"sentence": " The person  jumps twice ", "time_s": 2.0}, headers=alice_h
    )
    assert changed.status_code == 200
    body = changed.json()
    assert body["sentence"] == "The person jumps twice" and body["time_s"] == 2.0
    assert body["subject"] == "a person"
    by_admin = client.patch(url, json={"subject": "she"}, headers=admin_h)
    assert by_admin.status_code == 200 and by_admin.json()["subject"] == "she"
    assert by_admin.json()["sentence"] == "The person jumps twice"


def test_delete_annotation_own_only(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    _, alice_h = make_user(session_factory, "annotator")
    _, bob_h = make_user(session_factory, "annotator")
    _, admin_h = make_user(session_factory, "admin")
    first = post_annotation(client, alice_h, clip.id).json()["id"]
    second = post_annotation(client, alice_h, clip.id).json()["id"]
    assert client.delete(f"/api/v1/annotations/{first}", headers=bob_h).status_code == 403
    assert client.delete(f"/api/v1/annotations/{first}", headers=alice_h).status_code == 204
    assert client.get(f"/api/v1/annotations/{first}", headers=alice_h).status_code == 404
    assert client.delete(f"/api/v1/annotations/{second}", headers=admin_h).status_code == 204
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Annotation)) == 0


def test_create_annotation_racing_annotators_lose_nothing(app, session_factory, settings):
    clip = add_clip(session_factory, settings)
    users = [make_user(session_factory, "annotator") for _ in range(4)]
    n_each = 15
    barrier = threading.Barrier(len(users))
    accepted: dict[int, list[int]] = {}
    errors: list[str] = []

    def annotate(index: int, headers: dict[str, str]) -> None:
        ids = []
        with TestClient(app) as client:
            barrier.wait()
            for i in range(n_each):
                response = post_annotation(
                    client, headers, clip.id, time_s=0.1 * i, sentence=f"A person walks {i} steps."
                )
                if response.status_code == 201:
                    ids.append(response.json()["id"])
                else:
                    errors.append(response.text)
        accepted[index] = ids

    threads = [
        threading.Thread(target=annotate, args=(i, headers)) for i, (_, headers) in enumerate(users)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    all_ids = [i for ids in accepted.values() for i in ids]
    assert len(all_ids) == len(set(all_ids)) == len(users) * n_each
    with session_factory() as session:
        stored = session.execute(select(Annotation.id, Annotation.annotator_id)).all()
    assert sorted(i for i, _ in stored) == sorted(all_ids)
    per_user = {u.id: 0 for u, _ in users}
    for _, annotator_id in stored:
        per_user[annotator_id] += 1
    assert set(per_user.values()) == {n_each}
