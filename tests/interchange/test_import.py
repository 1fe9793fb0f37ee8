"""Importing annotations: dry run, one transaction, no duplicates, round trips.

Round trips go through a real empty instance: export, empty every table and the media store,
import the archive (its BVHs become the clips again), export again and compare after the
normalisation docs/interchange.md gives (ids and timestamps are the instance's own; annotator
ids gain the import's namespace; imported rows record their source).
"""

from __future__ import annotations

import csv
import io
import json
import shutil
import zipfile

import numpy as np
import pytest
from sqlalchemy import func, select

from app.annotation.models import Annotation, Segment
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.users.models import User
from tests.utils import make_user
from tests.utils.clips import add_clip
from tests.utils.databases import empty_all_tables
from tests.utils.interchange import post_import


def add_pairs(session_factory, settings, annotator_ids):
    """Three clips; on each a whole-clip segment and a part segment with two sentences each."""
    rng = np.random.default_rng(3)
    texts = {
        "walk": ["a person walks forward slowly", "someone takes a few steps forward"],
        "wave": ["a person waves with the right hand", "he raises an arm and waves"],
        "squat": ["a person squats down and stands up", "she bends her knees deeply"],
    }
    with session_factory() as session:
        from app.clips import service as clip_service

        for action, sentences in texts.items():
            clip, _ = clip_service.create_from_upload(
                session=session,
                media_dir=settings.media_dir,
                filename=f"{action}_01.bvh",
                data=make_clip(action, rng=rng).encode(),
                uploaded_by=None,
            )
            for start, end in ((0, clip.n_frames), (10, clip.n_frames // 2)):
                annotations = [
                    Annotation(
                        clip_id=clip.id,
                        annotator_id=who,
                        time_s=round(start / clip.fps, 3),
                        subject="a person",
                        sentence=f"{text} {'' if start == 0 else 'at first'}".strip(),
                        status="approved" if who == annotator_ids[0] else "pending",
                    )
                    for who, text in zip(annotator_ids, sentences, strict=True)
                ]
                session.add(
                    Segment(
                        clip_id=clip.id, start_frame=start, end_frame=end, annotations=annotations
                    )
                )
        session.commit()


def empty_instance(app, settings):
    """Every table emptied and the media store removed: a new instance on the same database."""
    empty_all_tables(app.state.engine)
    shutil.rmtree(settings.media_dir, ignore_errors=True)
    settings.media_dir.mkdir(parents=True)


def counts(session_factory):
    with session_factory() as session:
        return {
            model.__name__: session.scalar(select(func.count()).select_from(model))
            for model in (Clip, Annotation, Segment)
        }


def stored_files(settings):
    return sorted(p.name for p in settings.media_dir.rglob("*") if p.is_file())


def kit_motions(archive_bytes, namespace=None):
    """Each motion of a KIT archive as (clip, frames, sorted (annotator, sentence)), sorted."""
    motions = []
    with zipfile.ZipFile(io.BytesIO(archive_bytes)) as archive:
        for name in archive.namelist():
            if not name.endswith("_annotations.json"):
                continue
            sentences = json.loads(archive.read(name))
            meta = json.loads(archive.read(name.replace("_annotations", "_meta")))
            ours = meta["motionscribe"]
            annotators = [
                a if namespace is None else f"{namespace}:{a}" for a in ours["annotators"]
            ]
            motions.append(
                (
                    ours["clip_name"],
                    ours["start_frame"],
                    ours["end_frame"],
                    ours["fps"],
                    tuple(sorted(zip(annotators, sentences, ours["subjects"], strict=True))),
                )
            )
    return sorted(motions)


def test_kit_archive_dry_run_commit_and_round_trip(client, app, session_factory, settings):
    writer_a, _ = make_user(session_factory, "annotator", name="ann")
    writer_b, _ = make_user(session_factory, "annotator", name="bob")
    add_pairs(session_factory, settings, [writer_a.id, writer_b.id])
    _, admin = make_user(session_factory, "admin", name="root")
    exported = client.get("/api/v1/export/kit.zip", headers=admin)
    assert exported.status_code == 200
    before = kit_motions(exported.content, namespace="kit")
    assert len(before) == 6

    empty_instance(app, settings)
    _, researcher = make_user(session_factory, "researcher", name="rita")
    dry = post_import(client, researcher, exported.content, "kit.zip", format="kit")
    assert dry.status_code == 200, dry.text
    plan = dry.json()
    assert plan["committed"] is False
    assert sorted(plan["clips_created"]) == ["squat_01.bvh", "walk_01.bvh", "wave_01.bvh"]
    assert plan["n_sentences"] == 12 and plan["n_segments"] == 6 and plan["n_links"] == 12
    assert plan["n_refused"] == 0 and sorted(plan["annotators"]) == ["kit:ann", "kit:bob"]
    # A dry run writes nothing: no row, no file.
    assert counts(session_factory) == {"Clip": 0, "Annotation": 0, "Segment": 0}
    assert stored_files(settings) == []

    done = post_import(client, researcher, exported.content, "kit.zip", format="kit", commit=True)
    assert done.status_code == 201, done.text
    assert {k: v for k, v in done.json().items() if k != "committed"} == {
        k: v for k, v in plan.items() if k != "committed"
    }
    assert counts(session_factory) == {"Clip": 3, "Annotation": 12, "Segment": 6}
    with session_factory() as session:
        sources = set(session.scalars(select(Annotation.source)))
        statuses = set(session.scalars(select(Annotation.status)))
        imported = session.scalars(select(User).where(User.name.like("kit:%"))).all()
    assert sources == {"kit:kit.zip"} and statuses == {"pending"}
    assert {u.name for u in imported} == {"kit:ann", "kit:bob"}
    assert all(not u.is_active and u.password_hash is None for u in imported)
    # The namespaced ids cannot sign in.
    assert client.post(
        "/api/v1/auth/login", json={"name": "kit:ann", "password": "x" * 12}
    ).status_code in (401, 422)

    # The same file again adds nothing.
    again = post_import(client, researcher, exported.content, "kit.zip", format="kit", commit=True)
    assert again.status_code == 201
    body = again.json()
    assert body["n_sentences"] == 0 and body["n_sentences_present"] == 12
    assert body["n_segments"] == 0 and body["n_segments_present"] == 6 and body["n_links"] == 0
    assert body["clips_created"] == [] and len(body["clips_matched"]) == 3
    assert counts(session_factory) == {"Clip": 3, "Annotation": 12, "Segment": 6}

    # Export again: the same motions, spans and sentences, annotators in their namespace.
    _, admin = make_user(session_factory, "admin", name="root2")
    second = client.get("/api/v1/export/kit.zip", headers=admin)
    assert kit_motions(second.content) == before


def normalised_pairs(text, namespace=None):
    """The pairs CSV without what is the instance's own (ids, timestamps, the clip's id in its
    path, the import's source), annotators in the namespace; sorted."""
    rows = []
    for row in csv.DictReader(io.StringIO(text)):
        for column in (
            "segment_id",
            "annotation_id",
            "clip_id",
            "annotation_created_at",
            "annotation_updated_at",
            "clip",
            "source",
        ):
            row.pop(column)
        if namespace:
            row["annotator"] = f"{namespace}:{row['annotator']}"
        rows.append(tuple(sorted(row.items())))
    return sorted(rows)


def test_pairs_zip_round_trip_keeps_frames_and_status(client, app, session_factory, settings):
    writer_a, _ = make_user(session_factory, "annotator", name="ann")
    writer_b, _ = make_user(session_factory, "annotator", name="bob")
    add_pairs(session_factory, settings, [writer_a.id, writer_b.id])
    _, admin = make_user(session_factory, "admin", name="root")
    query = {"status": "all"}
    csv_before = client.get("/api/v1/export/dataset.csv", params=query, headers=admin).text
    archive = client.get("/api/v1/export/dataset.zip", params=query, headers=admin).content

    empty_instance(app, settings)
    _, admin = make_user(session_factory, "admin", name="root")
    done = post_import(
        client,
        admin,
        archive,
        "dataset.zip",
        format="pairs",
        namespace="lab",
        keep_status=True,
        commit=True,
    )
    assert done.status_code == 201, done.text
    assert done.json()["n_sentences"] == 12 and done.json()["n_refused"] == 0
    csv_after = client.get("/api/v1/export/dataset.csv", params=query, headers=admin).text
    assert normalised_pairs(csv_after) == normalised_pairs(csv_before, namespace="lab")
    # keep_status kept the verdicts (without it every sentence starts pending: the KIT test).
    with session_factory() as session:
        assert set(session.scalars(select(Annotation.status))) == {"approved", "pending"}


def test_humanml3d_round_trip(client, app, session_factory, settings):
    writer_a, _ = make_user(session_factory, "annotator", name="ann")
    writer_b, _ = make_user(session_factory, "annotator", name="bob")
    add_pairs(session_factory, settings, [writer_a.id, writer_b.id])
    _, admin = make_user(session_factory, "admin", name="root")
    before = client.get("/api/v1/export/humanml3d.zip", headers=admin).content

    empty_instance(app, settings)
    _, admin = make_user(session_factory, "admin", name="root")
    done = post_import(client, admin, before, "humanml3d.zip", format="humanml3d", commit=True)
    assert done.status_code == 201, done.text
    assert done.json()["n_sentences"] == 12 and done.json()["n_segments"] == 6
    after = client.get("/api/v1/export/humanml3d.zip", headers=admin).content

    def texts(archive_bytes):
        # Per segment, by clip and frames: its caption lines (the ids are the instance's own).
        with zipfile.ZipFile(io.BytesIO(archive_bytes)) as archive:
            index = list(
                csv.DictReader(io.StringIO(archive.read("HumanML3D/motionscribe.csv").decode()))
            )
            return sorted(
                (
                    row["clip_name"],
                    row["start_frame"],
                    row["end_frame"],
                    tuple(
                        sorted(
                            archive.read(f"HumanML3D/texts/{row['new_name']}.txt")
                            .decode()
                            .splitlines()
                        )
                    ),
                )
                for row in index
            )

    assert texts(after) == texts(before)


def hand_written_kit():
    """The KIT Motion-Language layout as its paper and files give it (no motion files): two
    motions; one of a clip this instance has (by its name's stem), one of a clip it lacks."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        meta = {
            "motion_annotation_tool": {"id": 1, "annotation_ids": [11, 12, 13]},
            "source": {
                "institution": {"name": "Karlsruhe Institute of Technology", "identifier": "kit"},
                "database": {"identifier": "kit", "motion_id": 3, "motion_file_id": 7},
            },
            "nb_annotations": 3,
        }
        archive.writestr("2017-06-22/00001_meta.json", json.dumps(meta))
        archive.writestr(
            "2017-06-22/00001_annotations.json",
            json.dumps(["A person walks forward.", "A human walks four steps.", "xq zzv prrt"]),
        )
        archive.writestr("2017-06-22/00002_meta.json", json.dumps({**meta, "nb_annotations": 1}))
        archive.writestr(
            "2017-06-22/00002_annotations.json", json.dumps(["Someone jumps up high."])
        )
    return buffer.getvalue()


def test_hand_written_kit_file_matches_by_name_and_refuses_with_reasons(
    client, session_factory, settings
):
    clip = add_clip(session_factory, settings, "walk", seed=1)
    with session_factory() as session:
        session.get(Clip, clip.id).name = "00001_mmm.bvh"
        session.commit()
    _, researcher = make_user(session_factory, "researcher")
    # Annotators only read: importing is for researchers and admins.
    _, annotator = make_user(session_factory, "annotator")
    data = hand_written_kit()
    assert post_import(client, annotator, data, "kit.zip", format="kit").status_code == 403

    plan = post_import(client, researcher, data, "kit.zip", format="kit").json()
    assert plan["clips_matched"] == ["00001"] and plan["clips_unmatched"] == ["00002"]
    assert plan["n_sentences"] == 2 and plan["n_segments"] == 1
    reasons = {r["where"]: r["reason"] for r in plan["refused"]}
    assert plan["n_refused"] == 2
    assert "not English words" in reasons["2017-06-22/00001_annotations.json sentence 3"] or (
        "sentence refused" in reasons["2017-06-22/00001_annotations.json sentence 3"]
    )
    assert "no clip named '00002'" in reasons["2017-06-22/00002_annotations.json sentence 1"]
    done = post_import(client, researcher, data, "kit.zip", format="kit", commit=True)
    assert done.status_code == 201
    with session_factory() as session:
        rows = session.execute(
            select(Annotation.sentence, Annotation.subject, Annotation.time_s, User.name)
            .join(User, User.id == Annotation.annotator_id)
            .order_by(Annotation.sentence)
        ).all()
        segment = session.scalars(select(Segment)).one()
    # KIT names no annotator: "unknown" in the namespace. The subject is read off the sentence
    # where the task's subject words (or openings used like them) start it, else the first.
    assert [(s, subj, u) for s, subj, _, u in rows] == [
        ("A human walks four steps.", "a person", "kit:unknown"),
        ("A person walks forward.", "a person", "kit:unknown"),
    ]
    assert (segment.start_frame, segment.end_frame) == (0, clip.n_frames)


def test_humanml3d_hand_written_texts_with_index_and_a_part_caption(
    client, session_factory, settings
):
    clip = add_clip(session_factory, settings, "kick", seed=2, duration_s=6.0)
    with session_factory() as session:
        session.get(Clip, clip.id).name = "kick_high_left02.bvh"
        session.commit()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr(
            "index.csv",
            "source_path,start_frame,end_frame,new_name\n"
            "./pose_data/KIT/3/kick_high_left02_poses.npy,0,100,000001.npy\n"
            "./pose_data/KIT/3/kick_high_left02.npy,20,80,000002.npy\n",
        )
        archive.writestr(
            "texts/000002.txt",
            "a man kicks with his left leg#a/DET man/NOUN kick/VERB with/ADP his/DET "
            "left/ADJ leg/NOUN#0.0#0.0\n"
            "a person lifts the left leg high#a/DET person/NOUN lift/VERB the/DET left/ADJ "
            "leg/NOUN high/ADV#0.5#1.5\n"
            "broken line without fields\n",
        )
        archive.writestr("texts/M000002.txt", "a man kicks with his right leg#x#0.0#0.0\n")
        archive.writestr("train.txt", "000002\n")
    _, researcher = make_user(session_factory, "researcher")
    done = post_import(
        client, researcher, buffer.getvalue(), "h3d.zip", format="humanml3d", commit=True
    )
    assert done.status_code == 201, done.text
    body = done.json()
    assert body["n_sentences"] == 2 and body["n_segments"] == 2, body
    assert body["n_refused"] == 2, body["refused"]
    with session_factory() as session:
        spans = sorted((s.start_frame, s.end_frame) for s in session.scalars(select(Segment)))
    fps = clip.fps
    # index.csv frames are at 20 fps: 20-80 is 1-4 s; the part caption is 0.5-1.5 s after it.
    assert spans == [(round(1.0 * fps), round(4.0 * fps)), (round(1.5 * fps), round(2.5 * fps))]


def test_a_failure_midway_leaves_nothing(client, app, session_factory, settings, monkeypatch):
    writer_a, _ = make_user(session_factory, "annotator", name="ann")
    writer_b, _ = make_user(session_factory, "annotator", name="bob")
    add_pairs(session_factory, settings, [writer_a.id, writer_b.id])
    _, admin = make_user(session_factory, "admin", name="root")
    archive = client.get("/api/v1/export/kit.zip", headers=admin).content
    empty_instance(app, settings)
    _, admin = make_user(session_factory, "admin", name="root")

    from app.interchange import service

    real = service._segment
    made = []

    def failing(*args, **kwargs):
        made.append(1)
        if len(made) == 4:  # clips, users, segments and sentences are written by now
            raise RuntimeError("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(service, "_segment", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        post_import(client, admin, archive, "kit.zip", format="kit", commit=True)
    assert counts(session_factory) == {"Clip": 0, "Annotation": 0, "Segment": 0}
    with session_factory() as session:
        assert session.scalar(select(func.count()).where(User.name.like("kit:%"))) == 0
    assert stored_files(settings) == []


@pytest.mark.parametrize(
    ("data", "fields", "message"),
    [
        (b"not a zip, not csv", {"format": "kit"}, "holds no KIT"),
        (b"a,b\n1,2\n", {"format": "pairs"}, "missing column(s) clip, start_s, end_s, sentence"),
        (b"x", {"format": "elan-ish"}, "format must be one of"),
        (b"x", {}, "format must be one of"),
        (b"clip,start_s,end_s,sentence\n", {"format": "pairs", "namespace": "a:b"}, "namespace"),
        (b"clip,start_s,end_s,sentence\n", {"format": "pairs", "commit": "maybe"}, "commit must"),
    ],
)
def test_bad_uploads_are_422_with_the_reason(client, session_factory, data, fields, message):
    _, researcher = make_user(session_factory, "researcher")
    response = post_import(client, researcher, data, "upload.bin", **fields)
    assert response.status_code == 422, response.text
    assert message in response.json()["detail"]


def test_archives_that_escape_or_balloon_are_refused(client, session_factory, settings):
    """A member outside the archive (``../``) or an archive expanding past 20 times its size is
    refused whole, before anything is read into the database or the store."""
    _, researcher = make_user(session_factory, "researcher")
    escape = io.BytesIO()
    with zipfile.ZipFile(escape, "w") as archive:
        archive.writestr("../../00001_annotations.json", '["A person walks forward."]')
    balloon = io.BytesIO()
    with zipfile.ZipFile(balloon, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("00001_annotations.json", '["A person walks forward."]')
        archive.writestr("padding.bin", b"\0" * 20_000_000)
    for data, message in (
        (escape.getvalue(), "points outside it"),
        (balloon.getvalue(), "expands to more than 20 times its size"),
    ):
        response = post_import(client, researcher, data, "kit.zip", format="kit", commit=True)
        assert response.status_code == 422, response.text
        assert message in response.json()["detail"]
    assert counts(session_factory) == {"Clip": 0, "Annotation": 0, "Segment": 0}
    assert stored_files(settings) == []
