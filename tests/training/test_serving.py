"""POST /api/v1/describe: sentences for an uploaded clip, with the errors a client can act on."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from sqlalchemy import func, select

from app.annotation.models import Annotation, Segment
from app.clips.models import Clip
from app.demo.synthetic import DEMO_SENTENCES, make_clip
from app.jobs.models import Job
from app.motion.bvh import parse_bvh, write_bvh
from app.training import versions as version_service
from app.training.models import ModelVersion, TrainingRun
from tests.utils import make_user, written_with_subject
from tests.utils.training import build_dataset, train


def upload(client, headers, data, **fields):
    return client.post(
        "/api/v1/describe",
        headers=headers,
        files={"file": ("new.bvh", data, "application/octet-stream")},
        data={name: str(value) for name, value in fields.items()},
    )


def row_counts(session_factory):
    with session_factory() as session:
        return [
            session.scalar(select(func.count()).select_from(table))
            for table in (Clip, Annotation, Segment, Job, TrainingRun, ModelVersion)
        ]


def test_describe_new_clip_returns_sentences_and_symbols(client, session_factory, settings, rng):
    actions_of = build_dataset(session_factory, settings, rng)
    train(session_factory, settings)
    # A researcher sees every meaning (annotators: tests/security/test_describe_privacy.py).
    _, headers = make_user(session_factory, "researcher")
    before, files_before = row_counts(session_factory), sorted(settings.data_dir.rglob("*"))
    data = make_clip("wave", rng=np.random.default_rng(99), duration_s=2.0).encode()
    response = upload(client, headers, data, k=3)
    assert response.status_code == 200, response.text
    body = response.json()
    with session_factory() as session:
        active = session.scalar(select(ModelVersion).where(ModelVersion.is_active))
    assert body["model_version"] == active.id
    assert 1 <= len(body["sentences"]) <= 3
    assert all(0.0 <= s["probability"] <= 1.0 for s in body["sentences"])
    assert isinstance(body["not_sure"], bool) and body["timeline"] is None
    weights = [s["weight"] for s in body["symbols"]]
    assert weights == sorted(weights, reverse=True)
    assert len(body["symbols"]) >= 3
    top = body["symbols"][0]
    assert set(top) == {"id", "segment_ids", "log_likelihood", "weight"}
    assert top["weight"] > 0 and top["segment_ids"]
    # The best symbol stands for wave segments, and the best sentence is a wave sentence.
    assert Counter(actions_of[i] for i in top["segment_ids"]).most_common(1)[0][0] == "wave"
    assert body["sentences"][0]["text"] in DEMO_SENTENCES["wave"]
    # Nothing stored: no row, no file.
    assert row_counts(session_factory) == before
    assert sorted(settings.data_dir.rglob("*")) == files_before


def test_describe_segment_of_a_clip(client, session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    train(session_factory, settings)
    # A researcher sees every meaning (annotators: tests/security/test_describe_privacy.py).
    _, headers = make_user(session_factory, "researcher")
    data = make_clip("squat", rng=rng, duration_s=3.0).encode()
    response = upload(client, headers, data, start_s=0.5, end_s=2.5, k=1)
    assert response.status_code == 200, response.text
    assert len(response.json()["sentences"]) == 1
    outside = upload(client, headers, data, start_s=10, end_s=12)
    assert outside.status_code == 422 and "too few frames" in outside.json()["detail"]
    reversed_ = upload(client, headers, data, start_s=2, end_s=1)
    assert reversed_.status_code == 422 and "not after start" in reversed_.json()["detail"]


def test_describe_with_a_subject_and_a_timeline(client, session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    train(session_factory, settings)
    # A researcher sees every meaning (annotators: tests/security/test_describe_privacy.py).
    _, headers = make_user(session_factory, "researcher")
    rng = np.random.default_rng(5)
    # Two motions back to back: a walk, then a squat.
    walk = make_clip("walk", rng=rng, duration_s=3.0)
    squat = make_clip("squat", rng=rng, duration_s=3.0)
    first, second = parse_bvh(walk), parse_bvh(squat)
    joined = write_bvh(
        type(first)(
            joints=first.joints,
            frame_time=first.frame_time,
            frames=np.concatenate([first.frames, second.frames]),
            channel_offsets=first.channel_offsets,
        )
    )
    response = upload(client, headers, joined.encode(), k=2, subject="She", timeline="true")
    assert response.status_code == 200, response.text
    body = response.json()
    assert all(written_with_subject(s["text"], "she") for s in body["sentences"])
    pieces = body["timeline"]
    assert pieces and pieces[0]["start_s"] == 0.0
    assert pieces[-1]["end_s"] == pytest.approx(6.0, abs=0.2)
    assert all(a["end_s"] == b["start_s"] for a, b in zip(pieces, pieces[1:], strict=False))
    for piece in pieces:
        assert 1 <= len(piece["sentences"]) <= 2 and isinstance(piece["not_sure"], bool)
        assert all(written_with_subject(s["text"], "she") for s in piece["sentences"])
    bad = upload(client, headers, walk.encode(), timeline="perhaps")
    assert bad.status_code == 422 and "timeline must be true or false" in bad.json()["detail"]
    symbols = upload(client, headers, walk.encode(), subject="!!!")
    assert symbols.status_code == 422 and "subject must be a few words" in symbols.json()["detail"]


def test_describe_before_any_model_is_409(client, session_factory, rng):
    _, headers = make_user(session_factory, "annotator")
    response = upload(client, headers, make_clip("walk", rng=rng).encode())
    assert response.status_code == 409
    assert "no model is trained yet" in response.json()["detail"]


def test_describe_bad_bvh_is_422_with_the_reader_message(client, session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    train(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    response = upload(client, headers, b"HIERARCHY\nROOT Hips\n{\n")
    assert response.status_code == 422
    assert response.json()["detail"].startswith("new.bvh: not a valid BVH file: line")
    empty = upload(client, headers, b"")
    assert empty.status_code == 422 and "empty file" in empty.json()["detail"]


def test_describe_checks_k_and_the_fields(client, session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    train(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    data = make_clip("walk", rng=rng).encode()
    for k in (0, 21):
        response = upload(client, headers, data, k=k)
        assert response.status_code == 422 and "k must be between 1 and 20" in response.text
    assert upload(client, headers, data, k="many").status_code == 422
    assert upload(client, headers, data, start_s="soon").status_code == 422
    no_file = client.post("/api/v1/describe", headers=headers, data={"k": "3"})
    assert no_file.status_code == 422 and "field 'file'" in no_file.json()["detail"]


def test_describe_over_the_size_limit_is_413(client, app, session_factory, rng):
    _, headers = make_user(session_factory, "annotator")
    app.state.settings.upload_max_bytes = 1000
    response = upload(client, headers, make_clip("walk", rng=rng).encode())
    assert response.status_code == 413
    assert "larger than the limit of 1000 bytes" in response.json()["detail"]


def test_describe_needs_a_signed_in_user(client):
    response = client.post("/api/v1/describe", files={"file": ("a.bvh", b"x")})
    assert response.status_code == 401
    bad = client.post(
        "/api/v1/describe", headers={"Authorization": "Bearer nope"}, files={"file": ("a", b"x")}
    )
    assert bad.status_code == 401


def test_describe_loads_the_active_model_once(client, session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    train(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    data = make_clip("walk", rng=rng).encode()
    with session_factory() as session:
        version, model = version_service.load_active_model(
            session=session, models_dir=settings.models_dir
        )
        again = version_service.load_active_model(session=session, models_dir=settings.models_dir)
        assert again[1] is model
    assert upload(client, headers, data).json()["model_version"] == version.id
    with session_factory() as session:
        assert (
            version_service.load_active_model(session=session, models_dir=settings.models_dir)[1]
            is model
        )


def test_describe_with_a_preview_keeps_the_upload_an_hour_for_its_video(
    client, session_factory, settings, rng
):
    """Issue 19 item 12: an uploaded clip gets a preview video the worker renders, kept for an
    hour and for its owner only, so the timeline can be played as for a library clip."""
    import os
    import time

    from app.clips import previews
    from worker import jobs as worker_jobs

    build_dataset(session_factory, settings, rng, clips_per_action=1)
    train(session_factory, settings)
    _, headers = make_user(session_factory, "researcher")
    _, other = make_user(session_factory, "researcher")
    n_clips = row_counts(session_factory)[0]
    data = make_clip("wave", rng=np.random.default_rng(5), duration_s=2.0).encode()
    response = upload(client, headers, data, k=2, preview="true")
    assert response.status_code == 200, response.text
    preview = response.json()["preview"]
    assert preview["status"] == "rendering" and preview["video_url"] is None
    token = preview["token"]
    assert preview["status_url"].endswith(f"/api/v1/describe/previews/{token}")
    assert client.get(preview["status_url"], headers=other).status_code == 404  # not theirs
    assert client.get(f"{preview['status_url']}/video", headers=headers).status_code == 404

    # The worker's job renders it (as the worker would run it).
    with session_factory() as session:
        job = session.scalar(select(Job).where(Job.kind == "preview"))
        assert job is not None and job.payload == {"token": token}
        worker_jobs.preview(session, job, media_dir=settings.media_dir)
    ready = client.get(preview["status_url"], headers=headers).json()
    assert ready["status"] == "ready" and ready["video_url"].endswith("/video")
    video = client.get(ready["video_url"], headers=headers)
    assert video.status_code == 200 and video.headers["content-type"] == "video/mp4"
    assert video.content[4:8] == b"ftyp"  # an MP4
    assert client.get(ready["video_url"], headers=other).status_code == 404
    # No clip row: a preview is not a clip.
    assert row_counts(session_factory)[0] == n_clips
    # An hour later it is gone, files and all.
    folder = settings.media_dir / previews.PREVIEW_DIR
    old = time.time() - previews.PREVIEW_TTL_S - 60
    for path in folder.iterdir():
        os.utime(path, (old, old))
    assert client.get(preview["status_url"], headers=headers).status_code == 404
    assert previews.remove_expired(settings.media_dir) >= 3
    assert list(folder.iterdir()) == []
    # Without asking, nothing is kept (test_describe_new_clip_returns_sentences_and_symbols).
    assert upload(client, headers, data, k=2).json()["preview"] is None
    bad = upload(client, headers, data, k=2, preview="perhaps")
    assert bad.status_code == 422
