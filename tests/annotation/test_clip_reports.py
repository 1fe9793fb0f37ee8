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
