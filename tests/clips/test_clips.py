"""Clips over HTTP: validated, size-limited, deduplicated uploads; search; media; deletion."""

import hashlib
import threading
from concurrent.futures import ThreadPoolExecutor

import anyio
import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, func, select

from app.annotation.models import Annotation, Segment
from app.clips import service as clip_service
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.jobs.models import Job
from tests.utils import make_user
from tests.utils.clips import add_clip

CLIPS = "/api/v1/clips"


def _bvh(action="walk", seed=0):
    return make_clip(action, rng=np.random.default_rng(seed)).encode()


def _upload(client, headers, data, filename="walk.bvh"):
    return client.post(CLIPS, files={"file": (filename, data)}, headers=headers)


def _error(response, status_code, *fragments):
    assert response.status_code == status_code, response.text
    body = response.json()
    assert list(body) == ["detail"] and isinstance(body["detail"], str), body
    for fragment in fragments:
        assert fragment in body["detail"], body


def _counts(session_factory):
    with session_factory() as session:
        return (
            session.scalar(select(func.count()).select_from(Clip)),
            session.scalar(select(func.count()).select_from(Job)),
        )


def _stored_files(settings):
    root = settings.media_dir
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


@pytest.fixture()
def researcher(session_factory):
    return make_user(session_factory, "researcher", password=None)


@pytest.fixture()
def headers(researcher):
    return researcher[1]


@pytest.fixture()
def limit_upload(app, settings):
    """Set the app's upload limit (bytes) for this test."""

    def apply(max_bytes):
        app.state.settings = settings.model_copy(update={"upload_max_bytes": max_bytes})

    return apply


# --- upload ----------------------------------------------------------------------------------


def test_create_clip_201_stores_file_row_and_render_job(client, researcher, settings):
    user, headers = researcher
    data = _bvh("walk")
    response = _upload(client, headers, data, filename="dataset-1_walk_normal_001.bvh")
    assert response.status_code == 201, response.text
    clip = response.json()
    assert clip["name"] == "dataset-1_walk_normal_001.bvh"
    assert clip["sha256"] == hashlib.sha256(data).hexdigest()
    assert clip["rig"] == "bandai" and clip["fps"] == pytest.approx(30.0)
    assert clip["n_frames"] > 2
    assert clip["duration_s"] == pytest.approx(clip["n_frames"] / clip["fps"], rel=0.05)
    assert clip["render_status"] == "pending"
    assert clip["video_url"] is None and clip["poster_url"] is None
    assert clip["n_annotations"] == 0 and clip["n_segments"] == 0
    assert clip["uploaded_by"] == user.id and clip["created_at"]
    assert [str(p) for p in _stored_files(settings)] == [f"clips/{clip['sha256']}.bvh"]
    assert (settings.media_dir / f"clips/{clip['sha256']}.bvh").read_bytes() == data
    assert client.get(f"{CLIPS}/{clip['id']}", headers=headers).json() == clip


def test_create_clip_duplicate_returns_existing_200(client, headers, session_factory):
    data = _bvh("run")
    first = _upload(client, headers, data, filename="a.bvh")
    again = _upload(client, headers, data, filename="b.bvh")
    assert first.status_code == 201 and again.status_code == 200
    assert again.json() == first.json()  # the existing clip, its first name kept
    assert _counts(session_factory) == (1, 1)


def test_create_clips_one_request_each(client, headers, session_factory):
    ids = [_upload(client, headers, _bvh(a), f"{a}.bvh").json()["id"] for a in ("bow", "jump")]
    assert len(set(ids)) == 2
    assert _counts(session_factory) == (2, 2)


@pytest.mark.parametrize(
    ("data", "fragments"),
    [
        (b"HIERARCHY\nROOT Hips\n{\n", ["bad.bvh: not a valid BVH file: line 3", "'}'"]),
        (b"", ["bad.bvh: empty file"]),
        (b"\x00\xff" * 100, ["bad.bvh: not a valid BVH file"]),
        (_bvh("wave").replace(b"Frames:", b"Frams:"), ["line ", "Frames: <n>"]),
    ],
)
def test_create_clip_bad_bvh_422_stores_nothing(
    client, headers, session_factory, settings, data, fragments
):
    response = _upload(client, headers, data, filename="bad.bvh")
    _error(response, 422, *fragments)
    assert _counts(session_factory) == (0, 0)
    assert _stored_files(settings) == []


@pytest.mark.parametrize(
    ("kwargs", "status_code", "fragment"),
    [
        ({"json": {"file": "walk"}}, 422, "multipart/form-data field 'file'"),
        ({"files": {"other": ("w.bvh", b"x")}}, 422, "field 'file'"),
        ({"data": {"file": "not a file"}, "files": {"x": ("", b"")}}, 422, "field 'file'"),
        ({"files": [("file", ("a.bvh", b"a")), ("file", ("b.bvh", b"b"))]}, 400, "Too many"),
    ],
)
def test_create_clip_needs_one_multipart_file(
    client, headers, session_factory, kwargs, status_code, fragment
):
    _error(client.post(CLIPS, headers=headers, **kwargs), status_code, fragment)
    assert _counts(session_factory) == (0, 0)


def test_create_clip_at_size_limit_accepted_one_byte_over_413(
    client, headers, session_factory, settings, limit_upload
):
    data = _bvh("squat")
    limit_upload(len(data) - 1)
    # The body fits the framing allowance, so the file's own bytes are what is counted.
    _error(_upload(client, headers, data), 413, f"limit of {len(data) - 1} bytes")
    assert _counts(session_factory) == (0, 0) and _stored_files(settings) == []
    limit_upload(len(data))
    assert _upload(client, headers, data).status_code == 201


def test_create_clip_declared_length_over_limit_413(
    client, headers, session_factory, settings, limit_upload
):
    limit_upload(1000)
    _error(_upload(client, headers, _bvh("kick")), 413, "limit of 1000 bytes")
    assert _counts(session_factory) == (0, 0) and _stored_files(settings) == []


def test_create_clip_stops_reading_oversized_stream_413(app, headers, session_factory, settings):
    """Chunked, with no Content-Length: refused part-way through, not after reading it all."""
    app.state.settings = settings.model_copy(update={"upload_max_bytes": 1000})
    boundary = "msboundary"
    body = (
        (
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="big.bvh"\r\n'
            "Content-Type: application/octet-stream\r\n\r\n"
        ).encode()
        + b"x" * 2_000_000
        + f"\r\n--{boundary}--\r\n".encode()
    )
    sent = 0

    async def chunks():
        nonlocal sent
        for i in range(0, len(body), 16 * 1024):
            sent += len(body[i : i + 16 * 1024])
            yield body[i : i + 16 * 1024]

    async def post():
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as c:
            return await c.post(
                CLIPS,
                content=chunks(),
                headers={**headers, "content-type": f"multipart/form-data; boundary={boundary}"},
            )

    # Its own thread: the browser tests' Playwright keeps an event loop in the main thread.
    with ThreadPoolExecutor(1) as pool:
        response = pool.submit(anyio.run, post).result()
    _error(response, 413, "limit of 1000 bytes")
    assert sent < 200_000, f"read {sent} of {len(body)} bytes before refusing"
    assert _counts(session_factory) == (0, 0) and _stored_files(settings) == []


def test_create_clip_same_file_concurrently_one_clip(app, headers, session_factory, settings):
    data = _bvh("turn-left")
    n = 4
    barrier = threading.Barrier(n)
    results = []

    def upload():
        barrier.wait()
        response = _upload(client, headers, data, filename="race.bvh")
        results.append((response.status_code, response.json()["id"]))

    with TestClient(app) as client:
        threads = [threading.Thread(target=upload) for _ in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert sorted(code for code, _ in results) == [200] * (n - 1) + [201], results
    assert len({clip_id for _, clip_id in results}) == 1
    assert _counts(session_factory) == (1, 1)
    digest = hashlib.sha256(data).hexdigest()
    assert (settings.media_dir / f"clips/{digest}.bvh").read_bytes() == data


def test_create_from_upload_loser_of_race_keeps_winners_file(session_factory, settings):
    """Another upload of the same bytes commits while this one is about to insert its row:
    this one returns the winner's clip and leaves the winner's BVH file in place."""
    data = _bvh("turn-right")
    winner = {}

    with session_factory() as session:

        def rival_commits_first(*_args):
            event.remove(session, "before_flush", rival_commits_first)

            def rival():
                with session_factory() as other:
                    winner["clip"], winner["created"] = clip_service.create_from_upload(
                        session=other,
                        media_dir=settings.media_dir,
                        filename="first.bvh",
                        data=data,
                        uploaded_by=None,
                    )

            thread = threading.Thread(target=rival)
            thread.start()
            thread.join()

        event.listen(session, "before_flush", rival_commits_first)
        clip, created = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename="second.bvh",
            data=data,
            uploaded_by=None,
        )
    assert winner["created"] and not created
    assert clip.id == winner["clip"].id and clip.name == "first.bvh"
    assert _counts(session_factory) == (1, 1)
    assert (settings.media_dir / winner["clip"].bvh_path).read_bytes() == data


# --- browse and search -----------------------------------------------------------------------


def _add_sentences(session_factory, clip_id, annotator_id, *sentences):
    with session_factory() as session:
        rows = [
            Annotation(
                clip_id=clip_id, annotator_id=annotator_id, time_s=0.5, subject="he", sentence=s
            )
            for s in sentences
        ]
        session.add_all(rows)
        session.commit()
        return [r.id for r in rows]


@pytest.fixture()
def three_clips(client, headers, researcher):
    user = researcher[0]
    ids = [
        _upload(client, headers, _bvh(a), f"{a}.bvh").json()["id"] for a in ("walk", "run", "bow")
    ]
    return user, ids


def test_read_clips_filters_by_sentence_words(client, headers, session_factory, three_clips):
    user, (walk, run, bow) = three_clips
    _add_sentences(session_factory, walk, user.id, "A person walks forward slowly.")
    _add_sentences(session_factory, run, user.id, "He RUNS forward.", "Someone jogs fast.")
    _add_sentences(session_factory, bow, user.id, "She bows 100% politely_ok.")

    def ids(**params):
        response = client.get(CLIPS, params=params, headers=headers)
        assert response.status_code == 200, response.text
        return [c["id"] for c in response.json()]

    assert ids() == [walk, run, bow]
    assert ids(q="forward") == [walk, run]
    assert ids(q="runs forward") == [run]  # every word, each anywhere in the clip's sentences
    assert ids(q="runs fast") == [run]
    assert ids(q="Forward WALK") == [walk]  # case-insensitive, substring ("walks")
    assert ids(q="walks jogs") == []
    assert ids(q="%") == [bow]  # LIKE wildcards are matched literally
    assert ids(q="s_b") == []  # "_" would match the space in "She bows"
    assert ids(q="politely_ok") == [bow]
    run_clip = client.get(f"{CLIPS}/{run}", headers=headers).json()
    assert run_clip["n_annotations"] == 2


def test_read_clips_render_status_and_paging(client, headers, session_factory, three_clips):
    _, (walk, run, bow) = three_clips
    with session_factory() as session:
        session.get(Clip, run).render_status = "ready"
        session.commit()
    response = client.get(CLIPS, params={"render_status": "ready"}, headers=headers)
    assert [c["id"] for c in response.json()] == [run]
    assert response.headers["x-total-count"] == "1"
    page = client.get(CLIPS, params={"offset": 1, "limit": 1}, headers=headers)
    assert [c["id"] for c in page.json()] == [run]
    assert page.headers["x-total-count"] == "3"
    bad = client.get(CLIPS, params={"render_status": "done"}, headers=headers)
    _error(bad, 422, "render_status must be one of", "'done'")
    assert client.get(CLIPS, params={"limit": 0}, headers=headers).status_code == 422


def test_read_clips_open_to_annotators(client, session_factory, three_clips):
    _, ann_headers = make_user(session_factory, "annotator", password=None)
    assert len(client.get(CLIPS, headers=ann_headers).json()) == 3


def test_read_clip_missing_404(client, headers):
    _error(client.get(f"{CLIPS}/4242", headers=headers), 404, "clip 4242 not found")


# --- media -----------------------------------------------------------------------------------


def _pretend_rendered(session_factory, settings, clip_id, video: bytes, poster: bytes):
    """What the render job leaves behind: the files, their paths and status ready."""
    (settings.media_dir / "renders").mkdir(parents=True, exist_ok=True)
    (settings.media_dir / f"renders/{clip_id}.mp4").write_bytes(video)
    (settings.media_dir / f"renders/{clip_id}.png").write_bytes(poster)
    with session_factory() as session:
        clip = session.get(Clip, clip_id)
        clip.video_path = f"renders/{clip_id}.mp4"
        clip.poster_path = f"renders/{clip_id}.png"
        clip.render_status = "ready"
        session.commit()


def test_read_clip_video_404_until_rendered_then_range_206(
    client, headers, session_factory, settings
):
    clip_id = _upload(client, headers, _bvh("walk-back")).json()["id"]
    _error(client.get(f"{CLIPS}/{clip_id}/video", headers=headers), 404, "no video yet", "wait")
    _error(client.get(f"{CLIPS}/{clip_id}/poster", headers=headers), 404, "no poster yet")
    video = np.random.default_rng(1).bytes(50_000)
    _pretend_rendered(session_factory, settings, clip_id, video, b"\x89PNG\r\n\x1a\n" + b"p" * 10)

    clip = client.get(f"{CLIPS}/{clip_id}", headers=headers).json()
    assert clip["video_url"] == f"{CLIPS}/{clip_id}/video"
    assert clip["poster_url"] == f"{CLIPS}/{clip_id}/poster"
    full = client.get(clip["video_url"], headers=headers)
    assert full.status_code == 200 and full.content == video
    assert full.headers["content-type"] == "video/mp4"
    assert full.headers["accept-ranges"] == "bytes"
    part = client.get(clip["video_url"], headers={**headers, "Range": "bytes=100-1099"})
    assert part.status_code == 206
    assert part.headers["content-range"] == f"bytes 100-1099/{len(video)}"
    assert part.content == video[100:1100]
    poster = client.get(clip["poster_url"], headers=headers)
    assert poster.status_code == 200 and poster.headers["content-type"] == "image/png"


def test_read_clip_video_failed_render_says_why(client, headers, session_factory):
    clip_id = _upload(client, headers, _bvh("punch")).json()["id"]
    with session_factory() as session:
        clip = session.get(Clip, clip_id)
        clip.render_status, clip.render_error = "failed", "ffmpeg exited with status 1"
        session.commit()
    response = client.get(f"{CLIPS}/{clip_id}/video", headers=headers)
    _error(response, 404, "render failed: ffmpeg exited with status 1")


def test_read_clip_video_file_missing_404(client, headers, session_factory, settings):
    clip_id = _upload(client, headers, _bvh("jump")).json()["id"]
    _pretend_rendered(session_factory, settings, clip_id, b"v", b"p")
    (settings.media_dir / f"renders/{clip_id}.mp4").unlink()
    _error(client.get(f"{CLIPS}/{clip_id}/video", headers=headers), 404, "file is missing")


# --- delete ----------------------------------------------------------------------------------


def test_delete_clip_removes_row_children_and_files(client, session_factory, settings, headers):
    admin, admin_headers = make_user(session_factory, "admin", password=None)
    clip_id = _upload(client, headers, _bvh("wave")).json()["id"]
    other_id = _upload(client, headers, _bvh("bow")).json()["id"]
    _pretend_rendered(session_factory, settings, clip_id, b"video", b"poster")
    (annotation_id,) = _add_sentences(session_factory, clip_id, admin.id, "He waves a hand.")
    with session_factory() as session:
        segment = Segment(clip_id=clip_id, start_frame=0, end_frame=10, author_id=admin.id)
        segment.annotations = [session.get(Annotation, annotation_id)]
        session.add(segment)
        session.commit()
    assert client.get(f"{CLIPS}/{clip_id}", headers=headers).json()["n_segments"] == 1

    assert client.delete(f"{CLIPS}/{clip_id}", headers=admin_headers).status_code == 204
    _error(client.get(f"{CLIPS}/{clip_id}", headers=headers), 404, "not found")
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Annotation)) == 0
        assert session.scalar(select(func.count()).select_from(Segment)) == 0
        remaining = session.get(Clip, other_id)
    assert [str(p) for p in _stored_files(settings)] == [remaining.bvh_path]
    _error(client.delete(f"{CLIPS}/{clip_id}", headers=admin_headers), 404, "not found")


def test_read_clip_bvh_returns_uploaded_bytes(client, session_factory):
    from app.demo.synthetic import make_clip

    _, researcher = make_user(session_factory, "researcher")
    _, annotator = make_user(session_factory, "annotator")
    data = make_clip("bow", rng=np.random.default_rng(3)).encode()
    created = client.post(
        "/api/v1/clips", files={"file": ("bow.bvh", data)}, headers=researcher
    ).json()
    response = client.get(f"/api/v1/clips/{created['id']}/bvh", headers=annotator)
    assert response.status_code == 200 and response.content == data
    assert client.get(f"/api/v1/clips/{created['id']}/bvh").status_code == 401


def test_clips_list_by_the_models_doubt_puts_unscored_clips_last(client, session_factory, settings):
    _, headers = make_user(session_factory, "researcher")
    ids = [add_clip(session_factory, settings, seed=i).id for i in range(4)]
    with session_factory() as session:
        for clip_id, doubt in zip(ids, (0.2, None, 0.9, 0.5), strict=True):
            session.get(Clip, clip_id).uncertainty = doubt
        session.commit()
    listed = client.get("/api/v1/clips", params={"order": "uncertain"}, headers=headers)
    assert listed.status_code == 200
    assert [c["id"] for c in listed.json()] == [ids[2], ids[3], ids[0], ids[1]]
    assert listed.headers["X-Total-Count"] == "4"
    page = client.get(
        "/api/v1/clips", params={"order": "uncertain", "offset": 1, "limit": 2}, headers=headers
    )
    assert [c["id"] for c in page.json()] == [ids[3], ids[0]]
    assert [c["id"] for c in client.get("/api/v1/clips", headers=headers).json()] == ids
    assert (
        client.get("/api/v1/clips", params={"order": "hardest"}, headers=headers).status_code == 422
    )


def test_a_common_word_is_counted_up_to_the_cap_and_said_to_be_at_least(
    client, session_factory, settings, monkeypatch
):
    """A word search counts its matches up to SEARCH_COUNT_CAP (the exact count of a common
    word would recheck every match); more is sent as that number with "at least" beside it,
    and the pages still reach every match. Without words the count stays exact."""
    from app.annotation import clip_library as library
    from tests.utils import add_annotation

    monkeypatch.setattr(library, "SEARCH_COUNT_CAP", 3)
    researcher_user, researcher = make_user(session_factory, "researcher")
    ids = [add_clip(session_factory, settings, seed=i).id for i in range(5)]
    for clip_id in ids:
        add_annotation(session_factory, clip_id, researcher_user.id, "a person walks forward")
    add_annotation(session_factory, ids[0], researcher_user.id, "someone jumps up high")
    common = client.get("/api/v1/clips", params={"q": "walks"}, headers=researcher)
    assert common.headers["X-Total-Count"] == "3"
    assert common.headers["X-Total-Count-At-Least"] == "true"
    assert [c["id"] for c in common.json()] == ids  # the page is not capped
    rare = client.get("/api/v1/clips", params={"q": "jumps"}, headers=researcher)
    assert rare.headers["X-Total-Count"] == "1" and "X-Total-Count-At-Least" not in rare.headers
    every = client.get("/api/v1/clips", headers=researcher)
    assert every.headers["X-Total-Count"] == "5" and "X-Total-Count-At-Least" not in every.headers
