"""Gold clips (issue 19 item 11): admins vouch for a clip's approved sentences; new annotators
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
