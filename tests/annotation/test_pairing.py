"""Bulk pairing over HTTP: whole-clip segments, segments at suggested boundaries, sentences
linked to the segment they were written in; one clip or many, all or nothing."""

from __future__ import annotations

from sqlalchemy import func, select

from app.annotation.bulk_pairing import containing_span, spans_between
from app.annotation.models import Segment, segment_annotations
from app.motion.bvh import write_bvh
from tests.utils import make_user
from tests.utils.annotation import post_annotation
from tests.utils.clips import add_clip
from tests.utils.motion import walk_then_squat


def test_spans_between_cover_the_clip_without_gaps():
    assert spans_between([30, 10, 10, 0, 90, 120], 90) == [(0, 10), (10, 30), (30, 90)]
    assert spans_between([], 5) == [(0, 5)]


def test_containing_span_prefers_the_shortest_and_owns_the_end():
    spans = [(1, 0, 90), (2, 30, 60), (3, 60, 90)]
    assert containing_span(45.0, spans, 90) == 2
    assert containing_span(60.0, spans, 90) == 3  # a segment's end frame is not inside it
    assert containing_span(90.0, spans, 90) == 3  # the clip's last instant
    assert containing_span(10.0, [(2, 30, 60)], 90) is None


def _counts(session_factory, clip_id):
    with session_factory() as session:
        n_segments = session.scalar(
            select(func.count()).select_from(Segment).where(Segment.clip_id == clip_id)
        )
        n_links = session.scalar(
            select(func.count())
            .select_from(segment_annotations)
            .join(Segment, Segment.id == segment_annotations.c.segment_id)
            .where(Segment.clip_id == clip_id)
        )
    return n_segments, n_links


def test_pair_clip_whole_clip_and_link_inside(client, session_factory, settings):
    clip = add_clip(session_factory, settings, duration_s=3.0)
    _, annotator = make_user(session_factory, "annotator")
    _, researcher = make_user(session_factory, "researcher")
    ids = [
        post_annotation(client, annotator, clip.id, time_s=t).json()["id"]
        for t in (0.0, 1.5, clip.duration_s)
    ]
    rejected = post_annotation(client, annotator, clip.id, time_s=2.0).json()["id"]
    client.post(
        f"/api/v1/annotations/{rejected}/review",
        json={"verdict": "rejected", "reason": "off"},
        headers=researcher,
    )
    url = f"/api/v1/clips/{clip.id}/pairing"
    assert client.post(url, json={"actions": ["whole_clip"]}, headers=annotator).status_code == 403
    response = client.post(url, json={"actions": ["everything"]}, headers=researcher)
    assert response.status_code == 422 and "whole_clip" in response.json()["detail"]
    assert client.post(url, json={"actions": []}, headers=researcher).status_code == 422

    response = client.post(url, json={"actions": ["whole_clip", "link_inside"]}, headers=researcher)
    assert response.status_code == 200, response.text
    body = response.json()
    (segment_id,) = body["created_segment_ids"]
    assert body["links"] == [{"segment_id": segment_id, "annotation_id": i} for i in ids]
    segment = client.get(f"/api/v1/segments/{segment_id}", headers=researcher).json()
    assert (segment["start_frame"], segment["end_frame"]) == (0, clip.n_frames)
    assert [a["id"] for a in segment["annotations"]] == ids  # the rejected one stays out

    # Again: nothing new, and it says why.
    body = client.post(
        url, json={"actions": ["whole_clip", "link_inside"]}, headers=researcher
    ).json()
    assert body["created_segment_ids"] == [] and body["links"] == []
    assert any("overlap" in note for note in body["notes"])
    assert _counts(session_factory, clip.id) == (1, 3)


def test_pair_clip_accepts_suggested_boundaries(client, session_factory):
    _, researcher = make_user(session_factory, "researcher")
    _, annotator = make_user(session_factory, "annotator")
    motion, junction = walk_then_squat(2)
    upload = client.post(
        "/api/v1/clips",
        files={"file": ("walk-squat.bvh", write_bvh(motion, precision=6).encode())},
        headers=researcher,
    ).json()
    clip_id, n_frames, fps = upload["id"], upload["n_frames"], upload["fps"]
    early = post_annotation(client, annotator, clip_id, time_s=0.2).json()["id"]
    late = post_annotation(client, annotator, clip_id, time_s=junction + 1.5).json()["id"]
    frames = client.get(f"/api/v1/clips/{clip_id}/boundaries", headers=researcher).json()["frames"]
    assert frames

    response = client.post(
        f"/api/v1/clips/{clip_id}/pairing",
        json={"actions": ["boundaries", "link_inside"]},
        headers=researcher,
    )
    assert response.status_code == 200, response.text
    body = response.json()
    segments = client.get(f"/api/v1/clips/{clip_id}/segments", headers=researcher).json()
    assert [s["id"] for s in segments] == body["created_segment_ids"]
    edges = [0, *frames, n_frames]
    assert [(s["start_frame"], s["end_frame"]) for s in segments] == list(
        zip(edges, edges[1:], strict=False)
    )
    linked = {link["annotation_id"]: link["segment_id"] for link in body["links"]}
    assert set(linked) == {early, late}
    by_id = {s["id"]: s for s in segments}
    assert by_id[linked[early]]["start_frame"] == 0
    assert (
        by_id[linked[late]]["start_frame"]
        <= (junction + 1.5) * fps
        < by_id[linked[late]]["end_frame"]
    )


def test_pair_clips_for_a_selection_is_all_or_nothing(client, session_factory, settings):
    _, researcher = make_user(session_factory, "researcher")
    _, annotator = make_user(session_factory, "annotator")
    clips = [add_clip(session_factory, settings, seed=s, duration_s=2.0) for s in range(3)]
    for clip in clips:
        post_annotation(client, annotator, clip.id, time_s=1.0)
    # One clip's BVH file gone: the whole request fails and nothing is written.
    (settings.media_dir / clips[2].bvh_path).rename(settings.media_dir / "moved.bvh")
    response = client.post(
        "/api/v1/pairing",
        json={"clip_ids": [c.id for c in clips], "actions": ["whole_clip", "boundaries"]},
        headers=researcher,
    )
    assert response.status_code == 404 and "missing" in response.json()["detail"]
    assert [_counts(session_factory, c.id) for c in clips] == [(0, 0)] * 3
    response = client.post(
        "/api/v1/pairing",
        json={"clip_ids": [clips[0].id, 99999], "actions": ["whole_clip"]},
        headers=researcher,
    )
    assert response.status_code == 404 and "99999" in response.json()["detail"]

    response = client.post(
        "/api/v1/pairing",
        json={"clip_ids": [clips[0].id, clips[1].id], "actions": ["whole_clip", "link_inside"]},
        headers=researcher,
    )
    assert response.status_code == 200, response.text
    assert [
        (r["clip_id"], len(r["created_segment_ids"]), len(r["links"])) for r in response.json()
    ] == [(clips[0].id, 1, 1), (clips[1].id, 1, 1)]
    assert [_counts(session_factory, c.id) for c in clips] == [(1, 1), (1, 1), (0, 0)]
