import csv
import io
import json
import re
import zipfile

import numpy as np
import pytest

from app.annotation.models import Annotation, Segment
from app.annotation.pair_rows import EXPORT_COLUMNS
from app.cli.main import main
from app.clips import service as clip_service
from app.clips.models import Clip
from app.demo.synthetic import DEMO_SENTENCES, make_clip
from app.export import service as export_service
from app.export._tagger import humanml3d_tokens
from app.pairs_format import neutralise_cell, restore_cell
from app.training.dataset import read_pairs
from tests.utils import make_user

CSV_URL = "/api/v1/export/dataset.csv"
DATASET_URL = "/api/v1/export/dataset.zip"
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
    # Readable and unique: the clip id and its name, as dataset.zip carries the file.
    assert first["clip"] == f"clips/{clip_id}-walk.bvh"
    assert first["annotator"] == "ann-one" and first["sentence"] == "a person walks forward"
    assert first["clip_name"] == "walk.bvh" and first["subject"] == "a person"
    # Seconds that give the stored frame indices back exactly at the clip's frame rate.
    assert round(float(first["start_s"]) * fps) == 7
    assert round(float(first["end_s"]) * fps) == n_frames - 5
    assert rows[1]["time_s"] == "1.25" and first["fps"] == "30"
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


def test_export_round_trip_through_motionscribe_train_and_evaluate(
    client, session_factory, settings, tmp_path, capsys
):
    """dataset.zip -> unzip -> ``motionscribe train`` and ``evaluate`` on it as it is:
    3 actions x 4 synthetic clips, 3 sentences each, whole clips and inner segments."""
    rng = np.random.default_rng(7)
    _, admin = make_user(session_factory, "admin")
    annotators = [make_user(session_factory, "annotator")[0] for _ in range(3)]
    n_segments = 0
    for action in ("walk", "wave", "squat"):
        phrasings = DEMO_SENTENCES[action]
        for take in range(4):
            clip_id, n_frames, _ = add_clip(
                session_factory, settings, action, rng, name=f"{action} take {take}.bvh"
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
    response = client.get(DATASET_URL, headers=admin)
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/zip"
    export = tmp_path / "export"
    zipfile.ZipFile(io.BytesIO(response.content)).extractall(export)
    pairs = export / "pairs.csv"
    rows = read_csv(pairs.read_text())
    assert {r["clip"] for r in rows} == {
        p.relative_to(export).as_posix() for p in (export / "clips").iterdir()
    }
    assert "clips/1-walk_take_0.bvh" in {r["clip"] for r in rows}
    assert len(read_pairs(pairs)) == n_segments

    capsys.readouterr()
    model = tmp_path / "model.msm"
    args = ["--clips", str(export), "--annotations", str(pairs), "-q"]
    assert main(["train", *args, "--out", str(model)]) == 0, capsys.readouterr().err
    assert model.is_file() and f"{n_segments} segments" in capsys.readouterr().out
    status = main(["evaluate", *args, "--test-fraction", "0.25", "-k", "3", "--json"])
    out = capsys.readouterr().out
    assert status == 0, out
    results = json.loads(out)
    assert [r["config"] for r in results] == [
        "paper",
        "default",
        "retrieval",
        "retrieval-rocket",
        "retrieval-descriptors",
    ]
    for result in results:
        assert result["n_segments"] == 3  # a quarter of the 12 clips held out
        assert result["n_train_segments"] == 9
        assert len(result["accuracy_at_k"]) == 3
        assert all(0.0 <= a <= 1.0 for a in result["accuracy_at_k"])
    # Distinct synthetic actions and shared phrasings: the held-out motions are recognised.
    default = results[1]
    assert default["symbol_accuracy"] >= 2 / 3
    assert default["accuracy_at_k"][-1] > 0


# HumanML3D's published layout (github.com/EricGuo5513/HumanML3D): index.csv at the top with
# exactly these columns, a row like "./pose_data/KIT/3/kick_high_left02_poses.npy,0,117,
# 000000.npy" (frames at 20 fps, end exclusive); HumanML3D/texts/<6 digits>.txt with
# caption#tokens#from#to lines; HumanML3D/{train,val,test,train_val,all}.txt listing ids, one
# a line (legacy/HumanML3D/val.txt: "012698\n012808\n...").
PUBLISHED_INDEX_HEADER = "source_path,start_frame,end_frame,new_name"
PUBLISHED_INDEX_ROW = re.compile(r"^\./[^,]+,\d+,\d+,\d{6}\.npy$")
PUBLISHED_SPLIT_FILES = {"train.txt", "val.txt", "test.txt", "train_val.txt", "all.txt"}
PUBLISHED_ID = re.compile(r"^\d{6}$")
PUBLISHED_TEXT_LINE = re.compile(
    r"^[^#]+#(?:[^#/ ]+/[A-Z]+(?: [^#/ ]+/[A-Z]+)*)?#\d+\.\d+#\d+\.\d+$"
)


def test_export_humanml3d_layout_matches_the_published_one(client, session_factory, settings, rng):
    _, admin = make_user(session_factory, "admin")
    who, _ = make_user(session_factory, "annotator")
    clip_id, n_frames, fps = add_clip(session_factory, settings, "wave", rng, name="wave 1.bvh")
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
    motion_id = f"{seg:06d}"
    names = set(archive.namelist())
    assert {f"HumanML3D/{n}" for n in PUBLISHED_SPLIT_FILES} <= names
    assert {"index.csv", f"HumanML3D/texts/{motion_id}.txt", f"clips/{clip_id}-wave_1.bvh"} <= names

    index = archive.read("index.csv").decode().splitlines()
    assert index[0] == PUBLISHED_INDEX_HEADER
    assert all(PUBLISHED_INDEX_ROW.match(row) for row in index[1:]), index
    (row,) = read_csv("\n".join(index))
    assert row["new_name"] == f"{motion_id}.npy"
    assert row["source_path"] == f"./clips/{clip_id}-wave_1.bvh"
    assert row["source_path"].removeprefix("./") in names
    # Frames at HumanML3D's 20 fps.
    assert (int(row["start_frame"]), int(row["end_frame"])) == (
        round(6 * 20 / fps),
        round((n_frames - 6) * 20 / fps),
    )
    lines = archive.read(f"HumanML3D/texts/{motion_id}.txt").decode().splitlines()
    assert all(PUBLISHED_TEXT_LINE.match(line) for line in lines), lines
    fields = [line.split("#") for line in lines]
    assert fields[0] == [
        "He raises his left hand and waves.",
        "he/PRON raise/VERB his/DET left/ADJ hand/NOUN and/CCONJ wave/VERB",
        "0.0",
        "0.0",
    ]
    assert fields[1][0] == "a person waves hello"  # '#' separates fields: dropped from captions
    splits = {
        name: archive.read(f"HumanML3D/{name}").decode().splitlines()
        for name in PUBLISHED_SPLIT_FILES
    }
    assert all(PUBLISHED_ID.match(i) for ids in splits.values() for i in ids)
    assert splits["all.txt"] == [motion_id]
    assert sorted(splits["train.txt"] + splits["val.txt"] + splits["test.txt"]) == [motion_id]
    assert splits["train_val.txt"] == splits["train.txt"] + splits["val.txt"]
    (ours,) = read_csv(archive.read("HumanML3D/motionscribe.csv").decode())
    assert ours["segment_id"] == str(seg) and ours["clip_id"] == str(clip_id)
    assert ours["split"] == export_service.clip_split(clip_id)
    assert (ours["start_frame"], ours["fps"], ours["n_texts"]) == ("6", "30", "2")


def test_humanml3d_split_is_by_clip_deterministic_and_stable(
    client, session_factory, settings, rng
):
    _, admin = make_user(session_factory, "admin")
    who, _ = make_user(session_factory, "annotator")
    segments = {}
    for i in range(24):
        clip_id, n_frames, _ = add_clip(session_factory, settings, "walk", rng, name=f"w{i}.bvh")
        for start, end in ((0, n_frames // 2), (n_frames // 2, n_frames)):
            seg, _ = add_segment(session_factory, clip_id, start, end, [(who.id, "he walks", 0.1)])
            segments[f"{seg:06d}"] = clip_id

    def splits(query=""):
        archive = zipfile.ZipFile(
            io.BytesIO(client.get(HUMANML3D_URL + query, headers=admin).content)
        )
        return {
            name: archive.read(f"HumanML3D/{name}.txt").decode().split()
            for name in ("train", "val", "test")
        }

    first = splits()
    assert first == splits()  # deterministic
    assert sorted(sum(first.values(), [])) == sorted(segments)  # every segment once
    for name, ids in first.items():
        # Both segments of a clip in the same split.
        assert all(export_service.clip_split(segments[i]) == name for i in ids)
    assert len(first["train"]) > len(first["test"]) > 0
    # The admin's shares; every file is there even when its split is empty.
    only_train = splits("?split=100,0,0")
    assert only_train == {"train": sorted(segments), "val": [], "test": []}
    assert client.get(HUMANML3D_URL + "?split=80,5", headers=admin).status_code == 422
    # More data later: clips keep their split.
    clip_id, n_frames, _ = add_clip(session_factory, settings, "walk", rng, name="late.bvh")
    add_segment(session_factory, clip_id, 0, n_frames, [(who.id, "he walks", 0.1)])
    later = splits()
    assert all(set(first[name]) <= set(later[name]) for name in first)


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
    # Issue 19 bug 3: the BVHs ship beside the JSON files, under the name the meta gives.
    bvh = f"clips/{clip_id}-bow.bvh"
    assert sorted(archive.namelist()) == sorted(
        [bvh, *(f"{s:05d}_{kind}.json" for s in (seg1, seg2) for kind in ("annotations", "meta"))]
    )
    with session_factory() as session:
        stored = settings.media_dir / session.get(Clip, clip_id).bvh_path
    assert archive.read(bvh) == stored.read_bytes()
    assert json.loads(archive.read(f"{seg1:05d}_annotations.json")) == [
        "a person bows",
        "someone bows politely",
    ]
    meta = json.loads(archive.read(f"{seg2:05d}_meta.json"))
    assert meta["nb_annotations"] == 1
    assert meta["motion_annotation_tool"] == {"id": seg2, "annotation_ids": ids2}
    assert meta["source"]["database"]["motion_id"] == clip_id
    ours = meta["motionscribe"]
    assert (ours["start_frame"], ours["end_frame"], ours["clip_path"]) == (10, 30, bvh)
    # The rate the Frame Time stands for (0.03333333333 s: 30, not 30.0000000003).
    assert (
        fps != 30
        and ours["fps"] == 30
        and '"fps": 30.0' in archive.read(f"{seg2:05d}_meta.json").decode()
    )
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

    from app.annotation.pair_rows import PairRow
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


def test_export_dataset_csv_writes_frame_times_and_rates_without_float_noise(
    client, session_factory, settings, rng
):
    """Frame Time 0.033333 is 30 fps in the fps column; seconds are frame x Frame Time with at
    most 6 decimals (the issue saw start_s=0.9999990000000001, fps=30.000030000029998)."""
    _, admin = make_user(session_factory, "admin")
    who, _ = make_user(session_factory, "annotator")
    text = re.sub(r"Frame Time: \S+", "Frame Time: 0.033333", make_clip("walk", rng=rng))
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename="walk.bvh",
            data=text.encode(),
            uploaded_by=None,
        )
        clip_id, fps = clip.id, clip.fps
    assert fps != 30.0  # what the database holds: 1 / 0.033333
    add_segment(session_factory, clip_id, 30, 61, [(who.id, "a person walks", 0.1 + 0.2)])
    (row,) = read_csv(client.get(CSV_URL, headers=admin).text)
    assert (row["start_s"], row["end_s"], row["fps"]) == ("0.99999", "2.033313", "30")
    assert row["time_s"] == "0.3"
    assert round(float(row["start_s"]) * fps) == 30 and round(float(row["end_s"]) * fps) == 61
    for column in ("start_s", "end_s", "time_s", "fps"):
        assert re.fullmatch(r"\d+(\.\d{1,6})?", row[column]), (column, row[column])


def test_export_include_unlinked_adds_whole_clip_rows_at_their_time(
    client, session_factory, settings, rng, tmp_path
):
    _, admin = make_user(session_factory, "admin")
    who, _ = make_user(session_factory, "annotator", name="writer")
    clip_id, n_frames, fps = add_clip(session_factory, settings, "bow", rng)
    seg, _ = add_segment(session_factory, clip_id, 0, 20, [(who.id, "he bows", 0.2)])
    with session_factory() as session:
        session.add_all(
            [
                Annotation(
                    clip_id=clip_id, annotator_id=who.id, time_s=t, subject="he", sentence=text
                )
                for t, text in ((1.5, "he stands up again"), (0.75, "he bends forward"))
            ]
        )
        session.commit()
    linked_only = read_csv(client.get(CSV_URL, headers=admin).text)
    assert [r["segment_id"] for r in linked_only] == [str(seg)]
    response = client.get(CSV_URL + "?include=unlinked", headers=admin)
    assert response.status_code == 200
    rows = read_csv(response.text)
    assert [(r["segment_id"], r["sentence"], r["time_s"]) for r in rows] == [
        (str(seg), "he bows", "0.2"),
        ("", "he bends forward", "0.75"),  # by time within the clip
        ("", "he stands up again", "1.5"),
    ]
    whole = rows[1]
    assert (whole["start_s"], whole["start_frame"], whole["end_frame"]) == ("0", "0", str(n_frames))
    assert round(float(whole["end_s"]) * fps) == n_frames
    # The learner reads the unlinked sentences of a clip as one whole-clip segment.
    path = tmp_path / "pairs.csv"
    path.write_bytes(response.content)
    segments = read_pairs(path)
    assert [s.sentences for s in segments] == [
        ["he bows"],
        ["he bends forward", "he stands up again"],
    ]
    bad = client.get(CSV_URL + "?include=everything", headers=admin)
    assert bad.status_code == 422 and "unlinked" in bad.json()["detail"]


def test_export_dataset_zip_refuses_when_a_clip_file_is_missing(
    client, session_factory, settings, rng
):
    _, admin = make_user(session_factory, "admin")
    who, _ = make_user(session_factory, "annotator")
    clip_id, n_frames, _ = add_clip(session_factory, settings, "walk", rng)
    add_segment(session_factory, clip_id, 0, n_frames, [(who.id, "he walks", 0.1)])
    for path in (settings.media_dir / "clips").glob("*.bvh"):
        path.unlink()
    response = client.get(DATASET_URL, headers=admin)
    assert response.status_code == 404
    assert response.json() == {
        "detail": f"clip {clip_id}'s BVH is missing from the media directory"
    }


def test_exports_choose_status_annotators_dates_and_part(client, session_factory, settings, rng):
    """Issue 19 item 10: what goes out is chosen on every export; the default, every sentence
    not rejected, is the pending ones too."""
    from datetime import UTC, datetime

    _, admin = make_user(session_factory, "admin")
    ana, _ = make_user(session_factory, "annotator", name="ana")
    ben, _ = make_user(session_factory, "annotator", name="ben")
    clips = [add_clip(session_factory, settings, "walk", rng, name=f"c{i}.bvh") for i in range(8)]
    written = {}
    for k, (clip_id, n_frames, _) in enumerate(clips):
        _, ids = add_segment(
            session_factory,
            clip_id,
            0,
            n_frames,
            [(ana.id, f"a person walks {k}", 0.1), (ben.id, f"he walks on {k}", 0.2)],
        )
        with session_factory() as session:
            for annotation_id, status, day in zip(
                ids, ("approved", "pending" if k % 2 else "rejected"), (1, 10), strict=True
            ):
                annotation = session.get(Annotation, annotation_id)
                annotation.status = status
                annotation.created_at = datetime(2026, 12, day, 12, 0, tzinfo=UTC)
                written[annotation_id] = (clip_id, status, day)
            session.commit()

    def exported(query=""):
        response = client.get(CSV_URL + query, headers=admin)
        assert response.status_code == 200, response.text
        return sorted(int(r["annotation_id"]) for r in read_csv(response.text))

    every = sorted(written)
    not_rejected = sorted(i for i, (_, s, _) in written.items() if s != "rejected")
    assert exported() == not_rejected  # the default: pending sentences go out too
    assert exported("?status=all") == every
    assert exported("?status=approved") == sorted(
        i for i, (_, s, _) in written.items() if s == "approved"
    )
    ana_ids = sorted(i for i, (_, _, d) in written.items() if d == 1)  # ana wrote on the 1st
    assert exported("?status=all&annotator=ana") == ana_ids
    assert exported("?status=all&annotator=ana,ben") == every
    assert exported("?status=all&since=2026-12-02") == sorted(set(every) - set(ana_ids))
    assert exported("?status=all&until=2026-12-01") == ana_ids  # that whole day included
    assert exported("?status=all&since=2026-12-01T12:00:00Z&until=2026-12-01T12:00:01Z") == (
        ana_ids
    )
    train = exported("?status=all&part=train")
    test = exported("?status=all&part=test")
    val = exported("?status=all&part=val")
    assert sorted(train + test + val) == every and train and not set(train) & set(test)
    assert {written[i][0] for i in train}.isdisjoint({written[i][0] for i in test})
    # The same choice on the archives.
    kit = zipfile.ZipFile(io.BytesIO(client.get(f"{KIT_URL}?annotator=ben", headers=admin).content))
    kit_sentences = [
        s for name in kit.namelist() if name.endswith("_annotations.json")
        for s in json.loads(kit.read(name))
    ]  # fmt: skip
    assert kit_sentences and all(s.startswith("he walks on") for s in kit_sentences)
    assert len(kit_sentences) == sum(
        1 for i, (_, s, d) in written.items() if d == 10 and s != "rejected"
    )
    counts = client.get("/api/v1/export/summary?annotator=ana", headers=admin).json()
    assert counts == {"sentences": 8, "segments": 8, "clips": 8, "annotators": 1}
    humanml = client.get(f"{HUMANML3D_URL}?part=test&status=approved", headers=admin)
    assert humanml.status_code == 200
    # An end before the start selects nothing; bad choices are refused with the reason.
    assert exported("?status=all&since=2026-12-05&until=2026-12-01") == []
    for query, code, message in (
        ("?annotator=nobody", 404, "no user is called 'nobody'"),
        ("?since=yesterday", 422, "since"),
        ("?status=maybe", 422, "status maybe is not one of"),
        ("?part=holdout", 422, "part"),
    ):
        for url in (CSV_URL, KIT_URL):
            response = client.get(url + query, headers=admin)
            assert response.status_code == code, (url, query, response.text)
            assert message in response.json()["detail"]
