"""Broken-video reports: skips with reason broken_video from several annotators flag a clip for
researchers (in the clip's JSON, as a filter), who read the comments and clear the flag."""

from __future__ import annotations

from tests.utils import make_user
from tests.utils.clips import add_clip


def _skip(client, headers, clip_id, reason, comment=None):
    response = client.post(
        "/api/v1/tasks/skip",
        json={"clip_id": clip_id, "time_s": 0.5, "reason": reason, "comment": comment},
        headers=headers,
    )
    assert response.status_code == 201, response.text


def test_clip_flagged_broken_by_two_annotators_until_cleared(client, session_factory, settings):
    broken = add_clip(session_factory, settings, seed=1)
    fine = add_clip(session_factory, settings, seed=2)
    _, researcher = make_user(session_factory, "researcher")
    annotators = [make_user(session_factory, "annotator")[1] for _ in range(3)]

    def flags():
        clips = client.get("/api/v1/clips", headers=researcher).json()
        return {c["id"]: (c["n_broken_reports"], c["flagged_broken"]) for c in clips}

    _skip(client, annotators[0], broken.id, "broken_video", "  the figure   flickers ")
    _skip(client, annotators[0], broken.id, "broken_video")  # the same annotator twice
    _skip(client, annotators[1], fine.id, "unclear", "too fast")
    assert flags() == {broken.id: (1, False), fine.id: (0, False)}
    _skip(client, annotators[1], broken.id, "broken_video")
    assert flags() == {broken.id: (2, True), fine.id: (0, False)}
    listed = client.get("/api/v1/clips?flagged=true", headers=researcher)
    assert [c["id"] for c in listed.json()] == [broken.id]
    assert listed.headers["X-Total-Count"] == "1"
    assert client.get(f"/api/v1/clips/{broken.id}", headers=researcher).json()["flagged_broken"]

    reports = client.get(f"/api/v1/clips/{broken.id}/reports", headers=researcher)
    assert reports.status_code == 200
    assert [(r["reason"], r["comment"], r["open"]) for r in reports.json()] == [
        ("broken_video", None, True),
        ("broken_video", None, True),
        ("broken_video", "the figure flickers", True),
    ]
    assert (
        client.get(f"/api/v1/clips/{broken.id}/reports", headers=annotators[0]).status_code == 403
    )

    cleared = client.post(f"/api/v1/clips/{broken.id}/reports/clear", headers=researcher)
    assert cleared.status_code == 200 and cleared.json()["flagged_broken"] is False
    assert flags()[broken.id] == (0, False)
    assert all(
        not r["open"]
        for r in client.get(f"/api/v1/clips/{broken.id}/reports", headers=researcher).json()
    )
    # New reports after clearing count again.
    _skip(client, annotators[2], broken.id, "broken_video")
    _skip(client, annotators[0], broken.id, "broken_video")
    assert flags()[broken.id] == (2, True)
    assert client.post("/api/v1/clips/999/reports/clear", headers=researcher).status_code == 404


def test_a_clip_reported_broken_does_not_come_back_to_its_reporter(
    client, session_factory, settings
):
    """Issue 19, bug 1: skip a clip (N), annotate until it returns, report it broken (F): the
    next task was the same clip at the same time."""
    clips = {c.id for c in (add_clip(session_factory, settings, seed=s) for s in (1, 2))}
    _, me = make_user(session_factory, "annotator")
    _, researcher = make_user(session_factory, "researcher")

    def next_clip():
        response = client.get("/api/v1/tasks/next", headers=me)
        assert response.status_code == 200, response.text
        return response.json()["clip_id"]

    broken = next_clip()  # two equally needy clips: whichever comes first (a random task key)
    (other,) = clips - {broken}
    _skip(client, me, broken, None)
    assert next_clip() == other
    saved = client.post(
        f"/api/v1/clips/{other}/annotations",
        json={"time_s": 0.5, "subject": "a person", "sentence": "A person walks forward."},
        headers=me,
    )
    assert saved.status_code == 201, saved.text
    # The other clip now waits (written for a moment ago): the skipped one comes back ...
    assert next_clip() == broken
    _skip(client, me, broken, "broken_video")
    # ... and once reported broken, never again for this annotator: the waiting clip instead.
    assert next_clip() == other
    assert next_clip() == other

    # With only the reported clip left, the annotator is told why there is nothing, and
    # another annotator still gets it (one report is not a verdict).
    admin = make_user(session_factory, "admin")[1]
    assert client.delete(f"/api/v1/clips/{other}", headers=admin).is_success
    nothing = client.get("/api/v1/tasks/next", headers=me)
    assert nothing.status_code == 404
    assert "reported as broken" in nothing.json()["detail"]
    _, someone_else = make_user(session_factory, "annotator")
    assert client.get("/api/v1/tasks/next", headers=someone_else).json()["clip_id"] == broken
    # Once a researcher clears the reports (the video was fixed), it is offered again.
    assert client.post(f"/api/v1/clips/{broken}/reports/clear", headers=researcher).is_success
    assert next_clip() == broken
