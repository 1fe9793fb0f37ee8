"""ELAN .eaf in and out: a clip's segments and sentences as tiers, exact to the frame."""

from __future__ import annotations

import io
import shutil
import zipfile

import numpy as np
from sqlalchemy import select

from app.annotation.models import Annotation, Segment
from app.clips import service as clip_service
from app.demo.synthetic import make_clip
from app.interchange.elan import read_elan
from app.users.models import User
from tests.utils import make_user
from tests.utils.databases import empty_all_tables
from tests.utils.interchange import post_import

ELAN_URL = "/api/v1/export/elan.zip"


def add_clip_with_segments(session_factory, settings, writers, *, fps):
    """A clip at ``fps`` with two segments at odd frames; each writer one sentence on each, and
    the first writer a second sentence on the first segment (a second tier of theirs)."""
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename=f"kick_{int(fps)}.bvh",
            data=make_clip("kick", rng=np.random.default_rng(int(fps)), fps=fps).encode(),
            uploaded_by=None,
        )
        spans = [(7, 41), (41, clip.n_frames - 3)]
        for n, (start, end) in enumerate(spans):
            texts = [(w, f"a person kicks with the {('left', 'right')[n]} leg") for w in writers]
            if n == 0:
                texts.append((writers[0], "someone lifts a leg and kicks forward"))
            annotations = [
                Annotation(
                    clip_id=clip.id,
                    annotator_id=w,
                    time_s=round((start + 5 + k) / fps, 3),  # written inside the segment
                    subject="a person",
                    sentence=t,
                )
                for k, (w, t) in enumerate(texts)
            ]
            session.add(
                Segment(clip_id=clip.id, start_frame=start, end_frame=end, annotations=annotations)
            )
        session.commit()
        return clip.name, spans


def eaf_contents(archive_bytes):
    """Per .eaf: the clip property and each sentence tier's (participant, spans and values)."""
    out = {}
    with zipfile.ZipFile(io.BytesIO(archive_bytes)) as archive:
        for name in archive.namelist():
            if not name.endswith(".eaf"):
                continue
            parsed = read_elan(archive.read(name), name)
            out[parsed.sentences[0].clip] = sorted(
                (s.annotator, s.start_s, s.end_s, s.sentence, s.time_s) for s in parsed.sentences
            )
    return out


def test_elan_export_opens_in_pympi_and_round_trips_exact_frames(
    client, app, session_factory, settings
):
    ann, _ = make_user(session_factory, "annotator", name="ann")
    bob, _ = make_user(session_factory, "annotator", name="bob")
    clips = {
        fps: add_clip_with_segments(session_factory, settings, [ann.id, bob.id], fps=fps)
        for fps in (30.0, 60.0)
    }
    _, admin = make_user(session_factory, "admin", name="root")
    exported = client.get(ELAN_URL, headers=admin)
    assert exported.status_code == 200, exported.text
    archive = zipfile.ZipFile(io.BytesIO(exported.content))
    names = sorted(archive.namelist())
    eafs = [n for n in names if n.endswith(".eaf")]
    assert len(eafs) == 2 and "README.txt" in names
    assert sum(n.startswith("clips/") for n in names) == 2
    # The file as ELAN's own library reads it: tiers, participants, times in ms.
    raw = archive.read(next(n for n in eafs if "kick_30" in n))
    parsed = read_elan(raw, "kick_30.eaf")
    assert {s.annotator for s in parsed.sentences} == {"ann", "bob"}
    starts = sorted({round(s.start_s * 1000) for s in parsed.sentences})
    assert starts == [233, 1367]  # frames 7 and 41 at 30 fps, in ms
    before = eaf_contents(exported.content)
    with session_factory() as session:
        written_at = sorted(session.scalars(select(Annotation.time_s)))

    # A new instance: every table and the media store emptied; the clips come from the BVHs.
    empty_all_tables(app.state.engine)
    shutil.rmtree(settings.media_dir)
    settings.media_dir.mkdir(parents=True)
    _, admin = make_user(session_factory, "admin", name="root")
    plan = post_import(client, admin, exported.content, "elan.zip", format="elan").json()
    assert plan["n_sentences"] == 10 and plan["n_segments"] == 4 and plan["n_refused"] == 0
    assert sorted(plan["clips_created"]) == ["kick_30.bvh", "kick_60.bvh"]
    done = post_import(client, admin, exported.content, "elan.zip", format="elan", commit=True)
    assert done.status_code == 201, done.text
    with session_factory() as session:
        spans = {(s.start_frame, s.end_frame) for s in session.scalars(select(Segment))}
        imported = set(session.scalars(select(User.name).where(User.name.like("elan:%"))))
        # When each sentence was written comes back from the "written" tiers (to the ms).
        assert sorted(session.scalars(select(Annotation.time_s))) == written_at
    expected = {span for _, clip_spans in clips.values() for span in clip_spans}
    assert spans == expected  # exact to the frame at 30 and 60 fps
    assert imported == {"elan:ann", "elan:bob"}
    again = client.get(ELAN_URL, headers=admin)
    after = eaf_contents(again.content)
    renamed = {
        clip: sorted((f"elan:{a}", s, e, t, w) for a, s, e, t, w in rows)
        for clip, rows in before.items()
    }
    assert after == renamed


HAND_WRITTEN_EAF = """<?xml version="1.0" encoding="UTF-8"?>
<ANNOTATION_DOCUMENT AUTHOR="lab" DATE="2026-01-05T10:00:00+01:00" FORMAT="3.0" VERSION="3.0"
    xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.mpi.nl/tools/elan/EAFv3.0.xsd">
  <HEADER MEDIA_FILE="" TIME_UNITS="milliseconds">
    <MEDIA_DESCRIPTOR MEDIA_URL="file:///data/videos/wave_07.mp4" MIME_TYPE="video/mp4"
        RELATIVE_MEDIA_URL="./videos/wave_07.mp4"/>
    <PROPERTY NAME="lastUsedAnnotationId">3</PROPERTY>
  </HEADER>
  <TIME_ORDER>
    <TIME_SLOT TIME_SLOT_ID="ts1" TIME_VALUE="500"/>
    <TIME_SLOT TIME_SLOT_ID="ts2" TIME_VALUE="1500"/>
    <TIME_SLOT TIME_SLOT_ID="ts3" TIME_VALUE="2000"/>
    <TIME_SLOT TIME_SLOT_ID="ts4" TIME_VALUE="2500"/>
  </TIME_ORDER>
  <TIER LINGUISTIC_TYPE_REF="default-lt" PARTICIPANT="P07" TIER_ID="description">
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a1" TIME_SLOT_REF1="ts1" TIME_SLOT_REF2="ts2">
      <ANNOTATION_VALUE>a person waves the right hand</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION>
    </ANNOTATION>
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a2" TIME_SLOT_REF1="ts3" TIME_SLOT_REF2="ts4">
      <ANNOTATION_VALUE></ANNOTATION_VALUE></ALIGNABLE_ANNOTATION>
    </ANNOTATION>
  </TIER>
  <TIER LINGUISTIC_TYPE_REF="default-lt" TIER_ID="notes">
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a3" TIME_SLOT_REF1="ts1" TIME_SLOT_REF2="ts4">
      <ANNOTATION_VALUE>camera shakes here</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION>
    </ANNOTATION>
  </TIER>
  <LINGUISTIC_TYPE GRAPHIC_REFERENCES="false" LINGUISTIC_TYPE_ID="default-lt"
      TIME_ALIGNABLE="true"/>
</ANNOTATION_DOCUMENT>
"""


def test_a_hand_written_eaf_with_a_chosen_tier(client, session_factory, settings):
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename="wave_07.bvh",
            data=make_clip("wave", rng=np.random.default_rng(7)).encode(),
            uploaded_by=None,
        )
    _, researcher = make_user(session_factory, "researcher")
    data = HAND_WRITTEN_EAF.encode()
    missing = post_import(client, researcher, data, "wave.eaf", format="elan", tiers="gloss")
    assert missing.json()["refused"][0]["reason"].startswith("no tier named gloss")
    done = post_import(
        client, researcher, data, "wave.eaf", format="elan", tiers="description", commit=True
    )
    assert done.status_code == 201, done.text
    body = done.json()
    # The media file names the clip; the empty annotation is refused; "notes" was not chosen.
    assert body["clips_matched"] == ["wave_07"] and body["n_sentences"] == 1
    assert body["n_refused"] == 1 and "empty annotation" in body["refused"][0]["reason"]
    with session_factory() as session:
        segment = session.scalars(select(Segment)).one()
        author = session.scalar(
            select(User.name).join(Annotation, Annotation.annotator_id == User.id)
        )
    assert (segment.start_frame, segment.end_frame) == (
        round(0.5 * clip.fps),
        round(1.5 * clip.fps),
    )
    assert author == "elan:P07"  # the tier's PARTICIPANT


def test_not_an_eaf_is_422(client, session_factory):
    _, researcher = make_user(session_factory, "researcher")
    response = post_import(client, researcher, b"<html></html>", "x.eaf", format="elan")
    assert response.status_code == 422 and "not an ELAN .eaf file" in response.json()["detail"]
