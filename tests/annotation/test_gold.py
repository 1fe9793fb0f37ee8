"""Gold clips: admins vouch for a clip's approved sentences; new annotators
qualify on such clips first and are told how their sentence compares; the Admin page's numbers."""

from __future__ import annotations

from sqlalchemy import update

from app.annotation.models import Annotation
from tests.utils import make_user
from tests.utils.annotation import post_annotation
from tests.utils.clips import add_clip


def test_gold_clips_qualify_new_annotators_and_measure_everyone(client, session_factory, settings):
    vouched = add_clip(session_factory, settings, "walk", seed=1)
    plain = add_clip(session_factory, settings, "wave", seed=2)
    expert, expert_h = make_user(session_factory, "annotator", name="eve")
    _, admin = make_user(session_factory, "admin")
    _, researcher = make_user(session_factory, "researcher")
    reference = post_annotation(
        client, expert_h, vouched.id, sentence="a person walks forward with long steps"
    ).json()["id"]
    url = f"/api/v1/clips/{vouched.id}/gold"
    # Gold needs a known good sentence: an approved one.
    refused = client.put(url, json={"gold": True}, headers=admin)
    assert refused.status_code == 409 and "no approved sentence" in refused.json()["detail"]
    with session_factory() as session:
        session.execute(
            update(Annotation).where(Annotation.id == reference).values(status="approved")
        )
        session.commit()
    assert client.put(url, json={"gold": True}, headers=researcher).status_code == 403
    marked = client.put(url, json={"gold": True}, headers=admin)
    assert marked.status_code == 200 and marked.json()["n_references"] == 1
    listed = client.get("/api/v1/gold-clips", headers=researcher).json()
    assert [(c["clip_id"], c["n_references"]) for c in listed] == [(vouched.id, 1)]

    # A new annotator's first task is the gold clip, whatever the need of the others.
    newbie, newbie_h = make_user(session_factory, "annotator", name="nat")
    task = client.get("/api/v1/tasks/next", headers=newbie_h).json()
    assert task["clip_id"] == vouched.id and task["gold"] is True
    assert task["reason"].startswith("qualification: gold task 1 of 3")
    mine = post_annotation(
        client, newbie_h, vouched.id, sentence="a person walks forward slowly"
    ).json()["id"]
    feedback = client.get(f"/api/v1/annotations/{mine}/gold-feedback", headers=newbie_h)
    assert feedback.status_code == 200, feedback.text
    body = feedback.json()
    assert body["closest"] == "a person walks forward with long steps"
    assert body["n_references"] == 1 and 0.3 < body["agreement"] < 1.0
    # No gold clip left to do: the usual choice again.
    after = client.get("/api/v1/tasks/next", headers=newbie_h).json()
    assert after["clip_id"] == plain.id and after["gold"] is False
    # Not on a gold clip: no feedback; not one's own sentence: none either.
    other = post_annotation(client, newbie_h, plain.id, sentence="a person waves a hand").json()
    assert (
        client.get(f"/api/v1/annotations/{other['id']}/gold-feedback", headers=newbie_h).status_code
        == 404
    )
    assert (
        client.get(f"/api/v1/annotations/{mine}/gold-feedback", headers=expert_h).status_code == 404
    )

    # The Admin page's numbers: gold agreement, time per task, skip rate.
    client.post("/api/v1/tasks/skip", json={"clip_id": plain.id, "time_s": 0.5}, headers=newbie_h)
    quality = {
        q["annotator"]: q for q in client.get("/api/v1/stats/annotators", headers=researcher).json()
    }
    assert quality["nat"]["n_gold"] == 1
    assert quality["nat"]["gold_agreement"] == body["agreement"]
    assert quality["nat"]["skip_rate"] == round(1 / 3, 3)
    assert quality["eve"]["n_gold"] == 0 and quality["eve"]["gold_agreement"] is None
    assert client.get("/api/v1/stats/annotators", headers=newbie_h).status_code == 403
    # Unmarked, it is an ordinary clip again.
    assert client.put(url, json={"gold": False}, headers=admin).status_code == 200
    assert client.get("/api/v1/gold-clips", headers=researcher).json() == []
    assert newbie.id and expert.id


def test_time_per_task_is_the_median_gap_of_the_newest_sentences(
    client, session_factory, settings, monkeypatch
):
    """Breaks (gaps over TASK_GAP_MAX_S) do not count, and only the newest RECENT_TASKS
    sentences do: an annotator who sped up is shown at their current pace."""
    from datetime import UTC, datetime, timedelta

    from app.annotation import gold

    monkeypatch.setattr(gold, "RECENT_TASKS", 4)
    clip = add_clip(session_factory, settings, "walk", seed=1)
    _, headers = make_user(session_factory, "annotator", name="pat")
    ids = [
        post_annotation(client, headers, clip.id, sentence=f"a person walks {i} steps").json()["id"]
        for i in range(7)
    ]
    # Seconds from the first: slow (60 s gaps), a break (an hour), then fast (10, 20, 30 s).
    offsets = [0, 60, 120, 3720, 3730, 3750, 3780]
    start = datetime(2026, 12, 1, tzinfo=UTC)
    with session_factory() as session:
        for annotation_id, offset in zip(ids, offsets, strict=True):
            session.execute(
                update(Annotation)
                .where(Annotation.id == annotation_id)
                .values(created_at=start + timedelta(seconds=offset))
            )
        session.commit()
        (pat,) = gold.annotator_quality(session=session)
    # The newest 5 sentences: gaps 3600 (a break, left out), 10, 20, 30 -> median 20 s.
    assert pat.n_sentences == 7 and pat.median_task_s == 20.0
    monkeypatch.setattr(gold, "RECENT_TASKS", 200)
    with session_factory() as session:
        (pat,) = gold.annotator_quality(session=session)
    # All of them: 60, 60, 10, 20, 30 -> median 30 s.
    assert pat.median_task_s == 30.0
