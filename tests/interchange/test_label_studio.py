"""Label Studio JSON in and out: video tasks with timeline regions and sentences, and
the active model's timeline as predictions to review there."""

from __future__ import annotations

import io
import json
import shutil
import zipfile

import numpy as np
from sqlalchemy import select, update

from app.annotation.models import Annotation, Segment
from app.clips import service as clip_service
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.users.models import User
from tests.utils import make_user
from tests.utils.databases import empty_all_tables
from tests.utils.interchange import post_import

URL = "/api/v1/export/label-studio.zip"


def add_clip(session_factory, settings, name, action, seed, fps=30.0):
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename=name,
            data=make_clip(action, rng=np.random.default_rng(seed), fps=fps).encode(),
            uploaded_by=None,
        )
        return clip


def add_segment(session_factory, clip, start, end, sentences):
    with session_factory() as session:
        session.add(
            Segment(
                clip_id=clip.id,
                start_frame=start,
                end_frame=end,
                annotations=[
                    Annotation(
                        clip_id=clip.id,
                        annotator_id=who,
                        time_s=start / clip.fps,
                        subject="a person",
                        sentence=text,
                    )
                    for who, text in sentences
                ],
            )
        )
        session.commit()


def tasks_of(archive_bytes):
    with zipfile.ZipFile(io.BytesIO(archive_bytes)) as archive:
        assert "label_config.xml" in archive.namelist()
        return json.loads(archive.read("tasks.json"))


def regions(tasks, namespace=""):
    """(clip, annotator, frames, sentences) of every annotation region, sorted."""
    out = []
    for task in tasks:
        for annotation in task["annotations"]:
            by_id = {}
            for result in annotation["result"]:
                by_id.setdefault(result["id"], {})[result["type"]] = result["value"]
            for found in by_id.values():
                (span,) = found["timelinelabels"]["ranges"]
                out.append(
                    (
                        task["data"]["clip"],
                        namespace + annotation["result"][0]["meta"]["annotator"],
                        (span["start"], span["end"]),
                        tuple(found.get("textarea", {}).get("text", [])),
                    )
                )
    return sorted(out)


def test_label_studio_export_predictions_and_round_trip(client, app, session_factory, settings):
    ann, _ = make_user(session_factory, "annotator", name="ann")
    bob, _ = make_user(session_factory, "annotator", name="bob")
    walk = add_clip(session_factory, settings, "walk_03.bvh", "walk", 3)
    wave = add_clip(session_factory, settings, "wave_04.bvh", "wave", 4, fps=60.0)
    add_segment(
        session_factory,
        walk,
        0,
        45,
        [(ann.id, "a person walks forward"), (bob.id, "someone takes a few steps")],
    )
    add_segment(session_factory, walk, 45, walk.n_frames, [(ann.id, "a person stops walking")])
    add_segment(session_factory, wave, 12, 101, [(bob.id, "a person waves a hand")])
    # The active model's timeline of the walk, as the uncertainty job stores it.
    with session_factory() as session:
        session.execute(
            update(Clip)
            .where(Clip.id == walk.id)
            .values(
                uncertainty_model=3,
                drafts=[
                    {
                        "start_s": 0.0,
                        "end_s": 1.5,
                        "sentence": "a person walks",
                        "predicate": "walks",
                        "probability": 0.8,
                    },
                    {
                        "start_s": 1.5,
                        "end_s": walk.duration_s,
                        "sentence": "a person stands",
                        "predicate": "stands",
                        "probability": 0.6,
                    },
                ],
            )
        )
        session.commit()
    _, admin = make_user(session_factory, "admin", name="root")
    exported = client.get(URL, headers=admin)
    assert exported.status_code == 200, exported.text
    tasks = tasks_of(exported.content)
    assert [t["data"]["clip"] for t in tasks] == ["walk_03.bvh", "wave_04.bvh"]
    assert tasks[1]["data"]["fps"] == 60.0
    before = regions(tasks)
    # No completed_by: Label Studio refuses one that is not its own user ("Unknown annotator's
    # email"); the name rides in each result's meta, which Label Studio keeps.
    assert all("completed_by" not in a for t in tasks for a in t["annotations"])
    # Label Studio's frames: the first is 1 and the end frame is included.
    assert ("walk_03.bvh", "ann", (1, 45), ("a person walks forward",)) in before
    assert ("wave_04.bvh", "bob", (13, 101), ("a person waves a hand",)) in before
    (prediction,) = tasks[0]["predictions"]
    assert prediction["model_version"] == "motionscribe-3" and prediction["score"] == 0.7
    spans = [r["value"]["ranges"][0] for r in prediction["result"] if r["type"] == "timelinelabels"]
    assert spans == [{"start": 1, "end": 45}, {"start": 46, "end": walk.n_frames}]
    assert tasks[1]["predictions"] == []

    empty_all_tables(app.state.engine)
    shutil.rmtree(settings.media_dir)
    settings.media_dir.mkdir(parents=True)
    _, admin = make_user(session_factory, "admin", name="root")
    done = post_import(
        client,
        admin,
        exported.content,
        "ls.zip",
        format="label-studio",
        namespace="ls",
        commit=True,
    )
    assert done.status_code == 201, done.text
    body = done.json()
    # The model's predictions are not imported: people's sentences only.
    assert body["n_sentences"] == 4 and body["n_segments"] == 3 and body["n_refused"] == 0
    after = regions(tasks_of(client.get(URL, headers=admin).content))
    assert after == regions(tasks, namespace="ls:")


def test_a_label_studio_project_export_as_its_users_download_it(client, session_factory, settings):
    """The JSON Label Studio writes for a video project with TimelineLabels and a per-region
    TextArea (no fps in the task: its default 24 fps applies), the video uploaded there."""
    add_clip(session_factory, settings, "wave_07.bvh", "wave", 7)
    project = [
        {
            "id": 41,
            "data": {"video": "/data/upload/3/9f2c41ab-wave_07.mp4"},
            "annotations": [
                {
                    "id": 12,
                    "completed_by": 2,
                    "was_cancelled": False,
                    "result": [
                        {
                            "id": "Xy1",
                            "type": "timelinelabels",
                            "from_name": "label",
                            "to_name": "video",
                            "origin": "manual",
                            "value": {
                                "ranges": [{"start": 13, "end": 36}],
                                "timelinelabels": ["Wave"],
                            },
                        },
                        {
                            "id": "Xy1",
                            "type": "textarea",
                            "from_name": "caption",
                            "to_name": "video",
                            "value": {"text": ["a person waves the left hand"]},
                        },
                        {
                            "id": "Zz9",
                            "type": "textarea",
                            "from_name": "caption",
                            "to_name": "video",
                            "value": {"text": ["a stray note"]},
                        },
                    ],
                },
                {"id": 13, "completed_by": 3, "was_cancelled": True, "result": []},
            ],
            "predictions": [],
        }
    ]
    _, researcher = make_user(session_factory, "researcher")
    done = post_import(
        client,
        researcher,
        json.dumps(project).encode(),
        "project.json",
        format="label-studio",
        commit=True,
    )
    assert done.status_code == 201, done.text
    body = done.json()
    assert body["clips_matched"] == ["wave_07"] and body["n_sentences"] == 1
    assert body["n_refused"] == 1 and "without a timeline region" in body["refused"][0]["reason"]
    with session_factory() as session:
        segment = session.scalars(select(Segment)).one()
        author = session.scalar(
            select(User.name).join(Annotation, Annotation.annotator_id == User.id)
        )
    # Frames 13..36 at 24 fps are 0.5-1.5 s: frames 15-45 of the 30 fps clip.
    assert (segment.start_frame, segment.end_frame) == (15, 45)
    assert author == "label-studio:2"


def test_not_label_studio_json_is_422(client, session_factory):
    _, researcher = make_user(session_factory, "researcher")
    response = post_import(client, researcher, b"{not json", "x.json", format="label-studio")
    assert (
        response.status_code == 422
        and "not a Label Studio JSON export" in response.json()["detail"]
    )
