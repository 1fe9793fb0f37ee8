import csv
import io
import json
import zipfile

import numpy as np
import pytest

from app import cli
from app.annotation.models import Annotation, Segment
from app.annotation.pairs import EXPORT_COLUMNS
from app.clips import service as clip_service
from app.export._tagger import humanml3d_tokens
from app.motion.synthetic import DEMO_SENTENCES, make_clip
from app.training.dataset import neutralise_cell, read_pairs, restore_cell
from tests.utils import make_user

CSV_URL = "/api/v1/export/dataset.csv"
HUMANML3D_URL = "/api/v1/export/humanml3d.zip"
KIT_URL = "/api/v1/export/kit.zip"


def add_clip(session_factory, settings, action, rng, name=None):
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename=name or f"{action}.bvh",
            data=make_clip(action, rng=rng).encode(),
            uploaded_by=None,
        )
        return clip.id, clip.n_frames, clip.fps


def add_segment(session_factory, clip_id, start_frame, end_frame, sentences, subject="a person"):
    """A segment of the clip with one annotation per (annotator id, sentence, time_s)."""
    with session_factory() as session:
        annotations = [
            Annotation(
                clip_id=clip_id, annotator_id=who, time_s=time_s, subject=subject, sentence=text
            )
            for who, text, time_s in sentences
        ]
        segment = Segment(
            clip_id=clip_id,
            start_frame=start_frame,
            end_frame=end_frame,
            annotations=annotations,
        )
        session.add(segment)
        session.commit()
        return segment.id, [a.id for a in annotations]


def read_csv(text):
    return list(csv.DictReader(io.StringIO(text)))


def test_export_requires_admin(client, session_factory):
    _, annotator = make_user(session_factory, "annotator")
    _, researcher = make_user(session_factory, "researcher")
    for url in (CSV_URL, HUMANML3D_URL, KIT_URL):
        assert client.get(url).status_code == 401
        assert client.get(url, headers=annotator).status_code == 403
        response = client.get(url, headers=researcher)
        assert response.status_code == 403
        assert "admin" in response.json()["detail"]


def test_export_dataset_csv_streams_one_row_per_pair(client, session_factory, settings, rng):
    _, admin = make_user(session_factory, "admin")
    ann1, _ = make_user(session_factory, "annotator", name="ann-one")
    ann2, _ = make_user(session_factory, "annotator", name="ann-two")
    clip_id, n_frames, fps = add_clip(session_factory, settings, "walk", rng)
    seg_a, (a1, a2) = add_segment(
        session_factory,
        clip_id,
        7,
        n_frames - 5,
        [(ann1.id, "a person walks forward", 0.5), (ann2.id, "someone is walking", 1.25)],
    )
    seg_b, (b1,) = add_segment(
        session_factory, clip_id, 0, 40, [(ann1.id, "he starts to walk", 0.1)]
    )

    response = client.get(CSV_URL, headers=admin)
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/csv")
    assert response.headers["content-disposition"].startswith("attachment;")
    assert response.text.splitlines()[0].split(",") == list(EXPORT_COLUMNS)
    rows = read_csv(response.text)
    assert [(r["segment_id"], r["annotation_id"]) for r in rows] == [
        (str(seg_a), str(a1)),
        (str(seg_a), str(a2)),
        (str(seg_b), str(b1)),
    ]
    first = rows[0]
    assert first["clip"].startswith("clips/") and (settings.media_dir / first["clip"]).is_file()
    assert first["annotator"] == "ann-one" and first["sentence"] == "a person walks forward"
    assert first["clip_name"] == "walk.bvh" and first["subject"] == "a person"
    # Seconds that give the stored frame indices back exactly at the clip's frame rate.
    assert round(float(first["start_s"]) * fps) == 7
    assert round(float(first["end_s"]) * fps) == n_frames - 5
    assert float(rows[1]["time_s"]) == 1.25
    assert first["annotation_created_at"][:4].isdigit()


def test_export_dataset_csv_with_no_pairs_is_header_only(client, session_factory):
    _, admin = make_user(session_factory, "admin")
    response = client.get(CSV_URL, headers=admin)
    assert response.status_code == 200
    assert response.text == ",".join(EXPORT_COLUMNS) + "\r\n"


@pytest.mark.parametrize(
    "value",
    [
        '=HYPERLINK("http://x")',
        "+1 walks",
        "-2+3",
        "@SUM(A1)",
        "\tcmd",
        "\rcmd",
        "'=already quoted",
        "''+two quotes",
        "'plain quote",
        "a person walks",
        "",
        "'",
    ],
)
def test_neutralise_cell_round_trips_and_defuses(value):
    safe = neutralise_cell(value)
    assert restore_cell(safe) == value
    assert not safe.startswith(("=", "+", "-", "@", "\t", "\r"))
    assert neutralise_cell(safe) != safe or not safe.lstrip("'").startswith(("=", "+", "-", "@"))


def test_export_dataset_csv_neutralises_formulas_and_sentences_round_trip(
    client, session_factory, settings, rng, tmp_path
):
    _, admin = make_user(session_factory, "admin")
    evil, _ = make_user(session_factory, "annotator", name="-2-cmd")
    sentences = [
        '=HYPERLINK("http://evil.example","a person walks")',
        "+a person walks forward",
        "-someone bows",
        "@someone waves",
        "'=a quoted formula stays quoted",
        "a plain sentence, he walks",
    ]
    clip_id, n_frames, _ = add_clip(session_factory, settings, "walk", rng)
    add_segment(
        session_factory,
        clip_id,
        0,
        n_frames,
        [(evil.id, s, 0.0) for s in sentences],
        subject="@SUM(1+1)",
    )
    response = client.get(CSV_URL, headers=admin)
    rows = read_csv(response.text)
    for row in rows:
        for column in ("sentence", "annotator", "subject", "clip_name"):
            assert not row[column].startswith(("=", "+", "-", "@", "\t", "\r")), row[column]
    assert rows[0]["annotator"] == "'-2-cmd" and rows[0]["subject"] == "'@SUM(1+1)"
    assert rows[0]["sentence"].startswith("'=HYPERLINK")
    # The learner reads back exactly what the annotators typed.
    path = tmp_path / "export.csv"
    path.write_bytes(response.content)
    (segment,) = read_pairs(path)
    assert segment.sentences == sentences
    assert segment.clip == rows[0]["clip"]


def test_export_round_trip_through_motionscribe_evaluate(
    client, session_factory, settings, tmp_path, capsys
):
    """Export -> ``motionscribe evaluate``: 3 actions x 4 synthetic clips, 3 sentences each."""
    rng = np.random.default_rng(7)
    _, admin = make_user(session_factory, "admin")
    annotators = [make_user(session_factory, "annotator")[0] for _ in range(3)]
    n_segments = 0
    for action in ("walk", "wave", "squat"):
        phrasings = DEMO_SENTENCES[action]
        for take in range(4):
            clip_id, n_frames, _ = add_clip(
                session_factory, settings, action, rng, name=f"{action}_{take}.bvh"
            )
            # Whole clips and inner segments, so frame -> seconds -> frame is exercised.
            start, end = (0, n_frames) if take % 2 == 0 else (3, n_frames - 4)
            add_segment(
                session_factory,
                clip_id,
                start,
                end,
                [
                    (who.id, phrasings[(take + i) % len(phrasings)], 0.3 * i)
                    for i, who in enumerate(annotators)
                ],
            )
            n_segments += 1
    response = client.get(CSV_URL, headers=admin)
    assert response.status_code == 200
    export = tmp_path / "export.csv"
    export.write_bytes(response.content)
    assert len(read_pairs(export)) == n_segments

    capsys.readouterr()
    status = cli.main(
        [
            "evaluate",
            "--clips",
            str(settings.media_dir),
            "--annotations",
            str(export),
            "--test-fraction",
            "0.25",
            "-k",
            "3",
            "--json",
            "-q",
        ]
    )
    out = capsys.readouterr().out
    assert status == 0, out
    results = json.loads(out)
    assert [r["config"] for r in results] == ["paper", "default"]
    for result in results:
        assert result["n_segments"] == 3  # a quarter of the 12 clips held out
        assert result["n_train_segments"] == 9
        assert len(result["accuracy_at_k"]) == 3
        assert all(0.0 <= a <= 1.0 for a in result["accuracy_at_k"])
    # Distinct synthetic actions and shared phrasings: the held-out motions are recognised.
    default = results[1]
    assert default["symbol_accuracy"] >= 2 / 3
    assert default["accuracy_at_k"][-1] > 0


def test_export_humanml3d_layout(client, session_factory, settings, rng):
    _, admin = make_user(session_factory, "admin")
    who, _ = make_user(session_factory, "annotator")
    clip_id, n_frames, fps = add_clip(session_factory, settings, "wave", rng)
    seg, _ = add_segment(
        session_factory,
        clip_id,
        6,
        n_frames - 6,
        [
            (who.id, "He raises his left hand and waves.", 1.0),
            (who.id, "a person waves #hello", 2.0),
        ],
    )
    response = client.get(HUMANML3D_URL, headers=admin)
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/zip"
    assert "humanml3d.zip" in response.headers["content-disposition"]
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    assert set(archive.namelist()) == {f"texts/{seg}.txt", "index.csv", "all.txt", "README.txt"}
    lines = archive.read(f"texts/{seg}.txt").decode().splitlines()
    fields = [line.split("#") for line in lines]
    assert all(len(f) == 4 for f in fields)
    assert fields[0] == [
        "He raises his left hand and waves.",
        "he/PRON raise/VERB his/DET left/ADJ hand/NOUN and/CCONJ wave/VERB",
        "0.0",
        "0.0",
    ]
    assert fields[1][0] == "a person waves hello"  # '#' separates fields: dropped from captions
    (index,) = read_csv(archive.read("index.csv").decode())
    assert index["new_name"] == str(seg) and index["clip_id"] == str(clip_id)
    assert (settings.media_dir / index["source_path"]).is_file()
    assert (int(index["start_frame"]), int(index["end_frame"])) == (6, n_frames - 6)
    assert float(index["fps"]) == fps and index["n_texts"] == "2"
    assert archive.read("all.txt").decode() == f"{seg}\n"


def test_export_kit_layout(client, session_factory, settings, rng):
    _, admin = make_user(session_factory, "admin")
    one, _ = make_user(session_factory, "annotator", name="kit-one")
    two, _ = make_user(session_factory, "annotator", name="kit-two")
    clip_id, n_frames, fps = add_clip(session_factory, settings, "bow", rng)
    seg1, ids1 = add_segment(
        session_factory,
        clip_id,
        0,
        n_frames,
        [(one.id, "a person bows", 0.5), (two.id, "someone bows politely", 0.7)],
    )
    seg2, ids2 = add_segment(session_factory, clip_id, 10, 30, [(two.id, "he bends forward", 0.4)])
    response = client.get(KIT_URL, headers=admin)
    assert response.status_code == 200
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    assert sorted(archive.namelist()) == sorted(
        f"{s:05d}_{kind}.json" for s in (seg1, seg2) for kind in ("annotations", "meta")
    )
    assert json.loads(archive.read(f"{seg1:05d}_annotations.json")) == [
        "a person bows",
        "someone bows politely",
    ]
    meta = json.loads(archive.read(f"{seg2:05d}_meta.json"))
    assert meta["nb_annotations"] == 1
    assert meta["motion_annotation_tool"] == {"id": seg2, "annotation_ids": ids2}
    assert meta["source"]["database"]["motion_id"] == clip_id
    ours = meta["motionscribe"]
    assert (ours["start_frame"], ours["end_frame"], ours["fps"]) == (10, 30, fps)
    assert ours["start_s"] == pytest.approx(10 / fps) and ours["annotators"] == ["kit-two"]
    assert json.loads(archive.read(f"{seg1:05d}_meta.json"))["motionscribe"]["annotators"] == [
        "kit-one",
        "kit-two",
    ]


@pytest.mark.parametrize(
    ("sentence", "tokens"),
    [
        (
            "A person walks forward and then turns left.",
            "a/DET person/NOUN walk/VERB forward/ADV and/CCONJ then/ADV turn/VERB left/ADV",
        ),
        (
            "Someone is running in a circle.",
            "someone/PRON is/AUX run/VERB in/ADP a/DET circle/NOUN",
        ),
        (
            "A man kicks with his right leg twice.",
            "a/DET man/NOUN kick/VERB with/ADP his/DET right/ADJ leg/NOUN twice/ADV",
        ),
        ("The person does a kick.", "the/DET person/NOUN do/VERB a/DET kick/NOUN"),
        (
            "He does not move to the left.",
            "he/PRON does/AUX not/PART move/VERB to/ADP the/DET left/NOUN",
        ),
        (
            "She stands up and glides backwards quickly.",
            "she/PRON stand/VERB up/ADP and/CCONJ glide/VERB backwards/ADV quickly/ADV",
        ),
        (
            "The man's arms swing while he's stepping sideways.",
            "the/DET man/NOUN arm/NOUN swing/VERB while/SCONJ he/PRON step/VERB sideways/ADV",
        ),
        ("a t-pose, 3 times", "a/DET tpose/NOUN time/NOUN"),
        ("", ""),
    ],
)
def test_humanml3d_tokens_tag_and_lemmatise(sentence, tokens):
    assert humanml3d_tokens(sentence) == tokens


def test_csv_chunks_stream_in_pieces_that_join_to_the_whole():
    from datetime import UTC, datetime

    from app.annotation.pairs import PairRow
    from app.export.service import CSV_CHUNK_ROWS, csv_chunks

    now = datetime(2026, 12, 14, tzinfo=UTC)
    rows = [
        PairRow(
            i, i, 1, "clips/x.bvh", "x.bvh", 30.0, 0, 30, f"sentence {i}", "a", "he", 0.0, now, now
        )
        for i in range(2 * CSV_CHUNK_ROWS + 7)
    ]
    chunks = list(csv_chunks(rows))
    assert len(chunks) == 3
    parsed = read_csv("".join(chunks))
    assert [r["sentence"] for r in parsed] == [f"sentence {i}" for i in range(len(rows))]
