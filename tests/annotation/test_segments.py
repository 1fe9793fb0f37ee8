"""Segments over HTTP: exact frames of the clip's own rate, linked sentences, warnings, roles."""

from __future__ import annotations

import numpy as np
import pytest

from app.annotation.segments import seconds_to_frame
from app.motion.features import slice_segment
from tests.utils import make_user
from tests.utils.annotation import post_annotation
from tests.utils.clips import add_clip


def post_segment(client, headers, clip_id, start_s, end_s, annotation_ids=(), **extra):
    return client.post(
        f"/api/v1/clips/{clip_id}/segments",
        json={"start_s": start_s, "end_s": end_s, "annotation_ids": list(annotation_ids), **extra},
        headers=headers,
    )


def test_seconds_to_frame_nearest_halves_up():
    assert seconds_to_frame(1.0333, 30.0) == 31
    assert seconds_to_frame(31 / 30, 30.0) == 31
    assert seconds_to_frame(0.5 / 30, 30.0) == 1  # half a frame rounds up (Python round: 0)
    assert all(seconds_to_frame(k / 60.0, 60.0) == k for k in range(0, 2000))
    assert all(seconds_to_frame(k / 120.0, 120.0) == k for k in range(0, 5000, 7))


@pytest.mark.parametrize(
    ("fps", "start_s", "end_s", "frames"),
    [(30.0, 1.0333, 2.0, (31, 60)), (60.0, 0.5, 1.0084, (30, 61)), (60.0, 0.0083, 1.0, (0, 60))],
)
def test_create_segment_stores_exact_frames(
    client, session_factory, settings, fps, start_s, end_s, frames
):
    clip = add_clip(session_factory, settings, fps=fps, duration_s=3.0)
    # The BVH's frame time has 7 decimals, so the clip's own rate is 30.000000003, not 30.
    assert clip.fps == pytest.approx(fps, rel=1e-6)
    fps = clip.fps
    _, headers = make_user(session_factory, "researcher")
    response = post_segment(client, headers, clip.id, start_s, end_s)
    assert response.status_code == 201, response.text
    body = response.json()
    assert (body["start_frame"], body["end_frame"]) == frames
    assert body["fps"] == fps
    assert body["start_s"] == frames[0] / fps and body["end_s"] == frames[1] / fps
    # The seconds shown select exactly those frames in the learner (exclusive end).
    rows = slice_segment(np.arange(clip.n_frames)[:, None], fps, body["start_s"], body["end_s"])
    assert rows[:, 0].tolist() == list(range(*frames))
    listed = client.get(f"/api/v1/clips/{clip.id}/segments", headers=headers).json()
    assert [(s["start_frame"], s["end_frame"]) for s in listed] == [frames]


def test_create_segment_rejects_bounds_outside_clip(client, session_factory, settings):
    clip = add_clip(session_factory, settings, fps=30.0, duration_s=2.0)
    _, headers = make_user(session_factory, "researcher")
    assert clip.n_frames == 60
    whole = post_segment(client, headers, clip.id, 0.0, clip.duration_s)
    assert whole.status_code == 201 and whole.json()["end_frame"] == 60
    for start_s, end_s in [(-0.1, 1.0), (1.0, 1.0), (1.5, 1.0), (1.0, 2.1), (1.0, 1.01)]:
        response = post_segment(client, headers, clip.id, start_s, end_s)
        assert response.status_code == 422, (start_s, end_s)
        detail = response.json()["detail"]
        assert detail.startswith(f"segment {start_s:g}-{end_s:g} s is frames ")
        assert "need 0 <= start < end <= 60" in detail


def test_create_segment_links_annotations_of_same_clip_only(client, session_factory, settings):
    clip = add_clip(session_factory, settings, seed=1)
    other = add_clip(session_factory, settings, "wave", seed=2)
    annotator, annotator_h = make_user(session_factory, "annotator")
    _, headers = make_user(session_factory, "researcher")
    mine = post_annotation(client, annotator_h, clip.id, time_s=0.5).json()["id"]
    foreign = post_annotation(
        client, annotator_h, other.id, sentence="A person waves a hand."
    ).json()["id"]

    rejected = post_segment(client, headers, clip.id, 0.0, 1.0, [mine, foreign, 9999])
    assert rejected.status_code == 422
    assert rejected.json()["detail"] == (
        f"annotation ids [{foreign}, 9999] are not annotations of clip {clip.id} "
        f"({foreign} belongs to clip {other.id}; 9999 does not exist); link only sentences "
        "written for this clip"
    )
    created = post_segment(client, headers, clip.id, 0.0, 1.0, [mine, mine])
    assert created.status_code == 201
    linked = created.json()["annotations"]
    assert linked == [
        {
            "id": mine,
            "sentence": "A person walks forward slowly.",
            "subject": "a person",
            "time_s": 0.5,
            "annotator_id": annotator.id,
            "annotator": annotator.name,
        }
    ]
    assert created.json()["warnings"] == []


def test_segment_warnings_name_overlaps_and_stray_annotations(client, session_factory, settings):
    clip = add_clip(session_factory, settings, fps=30.0, duration_s=3.0)
    _, annotator_h = make_user(session_factory, "annotator")
    _, headers = make_user(session_factory, "researcher")
    late = post_annotation(client, annotator_h, clip.id, time_s=2.5).json()["id"]
    # Made second but starting first: the warnings number segments as the page lists them
    # (by start), not by id.
    first = post_segment(client, headers, clip.id, 1.0, 2.0).json()
    second = post_segment(client, headers, clip.id, 0.5, 1.5, [late], allow_overlap=True).json()
    assert second["warnings"] == [
        "overlaps segment 2 (1.000-2.000 s) by 15 frames (0.500 s)",
        f"annotation {late} was written at 2.500 s, outside this segment (0.500-1.500 s)",
    ]
    again = client.get(f"/api/v1/segments/{first['id']}", headers=headers).json()
    assert again["warnings"] == ["overlaps segment 1 (0.500-1.500 s) by 15 frames (0.500 s)"]


def test_a_segment_that_overlaps_another_is_refused_unless_asked_for(
    client, session_factory, settings
):
    """Issue 19, bug 2: frames 10-60 inside a saved 0-95 segment saved with a warning only."""
    clip = add_clip(session_factory, settings, fps=30.0, duration_s=4.0)
    _, headers = make_user(session_factory, "researcher")
    whole = post_segment(client, headers, clip.id, 0.0, 95 / 30).json()
    inside = post_segment(client, headers, clip.id, 10 / 30, 60 / 30)
    assert inside.status_code == 409
    assert inside.json()["detail"] == (
        "frames 10-60 overlap segment 1 (frames 0-95) by 50 frames: move the bounds clear of "
        "it, or save with allow_overlap to keep overlapping segments"
    )
    later = post_segment(client, headers, clip.id, 95 / 30, 4.0).json()  # touching is fine
    assert later["warnings"] == []
    # New bounds that reach into the next segment are refused too, and nothing changes.
    url = f"/api/v1/segments/{later['id']}"
    moved = client.patch(url, json={"start_s": 90 / 30}, headers=headers)
    assert moved.status_code == 409 and "overlap segment 1 (frames 0-95)" in moved.text
    assert client.get(url, headers=headers).json()["start_frame"] == 95
    # Links alone never trip it; asked for, the overlap is kept (and warned about).
    assert client.patch(url, json={"annotation_ids": []}, headers=headers).status_code == 200
    kept = client.patch(url, json={"start_s": 90 / 30, "allow_overlap": True}, headers=headers)
    assert kept.status_code == 200 and kept.json()["start_frame"] == 90
    assert kept.json()["warnings"] == ["overlaps segment 1 (0.000-3.167 s) by 5 frames (0.167 s)"]
    nested = post_segment(client, headers, clip.id, 10 / 30, 60 / 30, allow_overlap=True)
    assert nested.status_code == 201
    listed = client.get(f"/api/v1/clips/{clip.id}/segments", headers=headers).json()
    assert [(s["start_frame"], s["end_frame"]) for s in listed] == [(0, 95), (10, 60), (90, 120)]
    assert whole["id"] == listed[0]["id"]


def test_update_segment_bounds_and_links(client, session_factory, settings):
    clip = add_clip(session_factory, settings, fps=30.0, duration_s=3.0, seed=3)
    other = add_clip(session_factory, settings, "wave", seed=4)
    _, annotator_h = make_user(session_factory, "annotator")
    _, headers = make_user(session_factory, "researcher")
    a, b, c = (post_annotation(client, annotator_h, clip.id).json()["id"] for _ in range(3))
    foreign = post_annotation(client, annotator_h, other.id).json()["id"]
    segment = post_segment(client, headers, clip.id, 0.0, 1.0, [a]).json()
    url = f"/api/v1/segments/{segment['id']}"

    moved = client.patch(url, json={"end_s": 2.0333}, headers=headers)
    assert moved.status_code == 200
    assert (moved.json()["start_frame"], moved.json()["end_frame"]) == (0, 61)
    assert client.patch(url, json={"start_s": 2.5}, headers=headers).status_code == 422

    replaced = client.patch(url, json={"annotation_ids": [b, c]}, headers=headers).json()
    assert [x["id"] for x in replaced["annotations"]] == [b, c]
    changed = client.patch(
        url, json={"add_annotation_ids": [a], "remove_annotation_ids": [b]}, headers=headers
    ).json()
    assert [x["id"] for x in changed["annotations"]] == [a, c]
    bad = client.patch(url, json={"add_annotation_ids": [foreign]}, headers=headers)
    assert bad.status_code == 422 and f"{foreign} belongs to clip {other.id}" in bad.text
    kept = client.get(url, headers=headers).json()
    assert [x["id"] for x in kept["annotations"]] == [a, c]
    assert (kept["start_frame"], kept["end_frame"]) == (0, 61)


def test_delete_segment_keeps_annotations(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    _, annotator_h = make_user(session_factory, "annotator")
    _, headers = make_user(session_factory, "researcher")
    a = post_annotation(client, annotator_h, clip.id).json()["id"]
    segment_id = post_segment(client, headers, clip.id, 0.0, 1.0, [a]).json()["id"]
    assert client.delete(f"/api/v1/segments/{segment_id}", headers=headers).status_code == 204
    assert client.get(f"/api/v1/segments/{segment_id}", headers=headers).status_code == 404
    assert client.get(f"/api/v1/annotations/{a}", headers=annotator_h).status_code == 200


def test_segments_need_researcher(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    _, annotator_h = make_user(session_factory, "annotator")
    response = post_segment(client, annotator_h, clip.id, 0.0, 1.0)
    assert response.status_code == 403
    assert response.json() == {"detail": "this needs the researcher role (you are annotator)"}
    assert client.get(f"/api/v1/clips/{clip.id}/segments", headers=annotator_h).status_code == 403
    _, admin_h = make_user(session_factory, "admin")
    assert post_segment(client, admin_h, clip.id, 0.0, 1.0).status_code == 201


def test_linking_sentences_schedules_auto_training_run(client, session_factory, settings):
    from sqlalchemy import select

    from app.training.models import TrainingRun

    settings.auto_train_threshold = 2
    clip = add_clip(session_factory, settings)
    _, annotator_h = make_user(session_factory, "annotator")
    _, headers = make_user(session_factory, "researcher")
    a, b = (post_annotation(client, annotator_h, clip.id).json()["id"] for _ in range(2))
    segment_id = post_segment(client, headers, clip.id, 0.0, 1.0, [a]).json()["id"]
    with session_factory() as session:
        assert session.scalars(select(TrainingRun)).all() == []
    response = client.patch(
        f"/api/v1/segments/{segment_id}", json={"add_annotation_ids": [b]}, headers=headers
    )
    assert response.status_code == 200
    with session_factory() as session:
        runs = session.scalars(select(TrainingRun)).all()
    assert [(r.trigger, r.status, r.n_pairs) for r in runs] == [("auto", "queued", 2)]
