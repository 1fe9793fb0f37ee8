"""HumanML3D joint positions (.npy) as clips: uploaded, rendered, segmented,
trained on and described like a BVH; the array of a BVH clip describes as the BVH does."""

from __future__ import annotations

import io

import numpy as np
from sqlalchemy import select

from app.clips.models import Clip
from app.demo.synthetic import make_motion
from app.jobs.models import Job
from app.motion.bvh import write_bvh
from tests.utils import make_user
from tests.utils.motion import humanml3d_array
from tests.utils.training import build_dataset, train
from worker import jobs as worker_jobs


def npy(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def upload(client, headers, name, data, url="/api/v1/clips", **fields):
    return client.post(
        url,
        headers=headers,
        files={"file": (name, data, "application/octet-stream")},
        data={k: str(v) for k, v in fields.items()},
    )


def test_an_array_is_a_clip_rendered_and_segmented_like_a_bvh(client, session_factory, settings):
    _, researcher = make_user(session_factory, "researcher")
    array = humanml3d_array(make_motion("walk", rng=np.random.default_rng(5), duration_s=3.0))
    response = upload(client, researcher, "000123.npy", npy(array))
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["name"] == "000123.npy" and body["n_frames"] == len(array)
    assert abs(body["fps"] - 20.0) < 1e-6
    # The same array again is the same clip.
    assert upload(client, researcher, "again.npy", npy(array)).status_code == 200
    with session_factory() as session:
        clip = session.get(Clip, body["id"])
        assert clip.rig == "humanml3d"
        job = session.scalars(select(Job).where(Job.kind == "render")).one()
        worker_jobs.render(session, job, media_dir=settings.media_dir)
        session.refresh(clip)
        assert clip.render_status == "ready", clip.render_error
    video = client.get(f"/api/v1/clips/{body['id']}/video", headers=researcher)
    assert video.status_code == 200 and video.content[4:8] == b"ftyp"
    # Its stored motion downloads as the BVH of its positions, named so.
    bvh = client.get(f"/api/v1/clips/{body['id']}/bvh", headers=researcher)
    assert bvh.content.startswith(b"HIERARCHY")
    assert "000123.npy.bvh" in bvh.headers["content-disposition"]
    segment = client.post(
        f"/api/v1/clips/{body['id']}/segments",
        json={"start_s": 0.5, "end_s": 2.0, "annotation_ids": []},
        headers=researcher,
    )
    assert segment.status_code == 201, segment.text
    assert (segment.json()["start_frame"], segment.json()["end_frame"]) == (10, 40)


def test_bad_arrays_are_422_and_store_nothing(client, session_factory, settings):
    _, researcher = make_user(session_factory, "researcher")
    cases = {
        "bad.npy": (b"not an array", "not a NumPy .npy file"),
        "shape.npy": (npy(np.zeros((10, 24, 3), dtype=np.float32)), "frames x 22 x 3"),
        "pickle.npy": (npy(np.array([None, 1], dtype=object)), "not a NumPy .npy array"),
    }
    for name, (data, message) in cases.items():
        response = upload(client, researcher, name, data)
        assert response.status_code == 422, response.text
        assert message in response.json()["detail"] and name in response.json()["detail"]
    long = np.zeros((settings.bvh_max_frames + 1, 22, 3), dtype=np.float32)
    response = upload(client, researcher, "long.npy", npy(long))
    assert response.status_code == 422 and "the limit is" in response.json()["detail"]
    with session_factory() as session:
        assert session.scalars(select(Clip)).all() == []
    assert [p for p in settings.media_dir.rglob("*") if p.is_file()] == []


def test_describing_the_array_of_a_bvh_gives_the_bvhs_top_sentence(
    client, session_factory, settings, rng
):
    """Arrays made from our BVH clips by forward kinematics (22 SMPL joints, metres, 20 fps):
    the model trained on BVH clips gives each the top sentence it gives the BVH itself."""
    build_dataset(session_factory, settings, rng, clips_per_action=3)
    train(session_factory, settings)
    _, researcher = make_user(session_factory, "researcher")
    same = 0
    actions = ("walk", "wave", "squat", "jump")
    for i, action in enumerate(actions):
        motion = make_motion(action, rng=np.random.default_rng(100 + i), duration_s=3.0)
        from_bvh = upload(
            client,
            researcher,
            f"{action}.bvh",
            write_bvh(motion).encode(),
            url="/api/v1/describe",
            k=1,
        )
        from_array = upload(
            client,
            researcher,
            f"{action}.npy",
            npy(humanml3d_array(motion)),
            url="/api/v1/describe",
            k=1,
        )
        assert from_bvh.status_code == 200 and from_array.status_code == 200, from_array.text
        top_bvh = from_bvh.json()["sentences"][0]["text"]
        top_array = from_array.json()["sentences"][0]["text"]
        print(f"{action}: BVH {top_bvh!r}, array {top_array!r}")
        same += top_bvh == top_array
    assert same == len(actions)


def test_a_model_trained_on_arrays_names_their_action_in_a_bvh(
    client, session_factory, settings, rng
):
    """Jumps known only as joint-position arrays: training reads them like BVH clips, and a jump
    recorded as a BVH is described with a jump's sentence."""
    from app.annotation.models import Annotation, Segment
    from app.clips import service as clip_service
    from app.demo.synthetic import DEMO_SENTENCES
    from app.training.models import TrainingRun

    build_dataset(session_factory, settings, rng, actions=("walk", "wave", "squat"))
    annotator, _ = make_user(session_factory, "annotator", name="arrays")
    with session_factory() as session:
        for i in range(4):
            motion = make_motion("jump", rng=np.random.default_rng(200 + i), duration_s=2.0)
            clip, created = clip_service.create_from_upload(
                session=session,
                media_dir=settings.media_dir,
                filename=f"jump_{i}.npy",
                data=npy(humanml3d_array(motion)),
                uploaded_by=None,
            )
            assert created and clip.rig == "humanml3d"
            sentences = DEMO_SENTENCES["jump"][i % 2 : i % 2 + 2]
            segment = Segment(clip_id=clip.id, start_frame=0, end_frame=clip.n_frames)
            segment.annotations = [
                Annotation(
                    clip_id=clip.id,
                    annotator_id=annotator.id,
                    time_s=0.5,
                    subject="a person",
                    sentence=s,
                )
                for s in sentences
            ]
            session.add(segment)
        session.commit()
    run_id = train(session_factory, settings)
    with session_factory() as session:
        run = session.get(TrainingRun, run_id)
        assert run.status == "succeeded", run.error
    _, researcher = make_user(session_factory, "researcher")
    query = make_motion("jump", rng=np.random.default_rng(300), duration_s=2.0)
    described = upload(
        client, researcher, "jump.bvh", write_bvh(query).encode(), url="/api/v1/describe", k=1
    )
    assert described.status_code == 200, described.text
    assert described.json()["sentences"][0]["text"] in DEMO_SENTENCES["jump"]
