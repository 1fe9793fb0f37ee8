"""``motionscribe export --out DIR``: the admin's dataset export as a folder on the server
(pairs.csv, README.txt, clips/<id>-<name>.bvh), the same CSV the API serves, and a round trip
through ``motionscribe train`` and ``evaluate`` on it as it is. Bad requests exit 1 and leave
nothing written."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.annotation.models import Annotation, Segment
from app.cli.main import main
from app.clips import service as clip_service
from app.clips.models import Clip
from app.demo.synthetic import DEMO_SENTENCES, make_clip
from app.training.dataset import read_pairs
from tests.utils import make_user

pytestmark = pytest.mark.slow

CSV_URL = "/api/v1/export/dataset.csv"


def _add_clip(session_factory, settings, action: str, rng, name: str) -> tuple[int, int]:
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename=name,
            data=make_clip(action, rng=rng).encode(),
            uploaded_by=None,
        )
        return clip.id, clip.n_frames


def _add_segment(session_factory, clip_id, start_frame, end_frame, sentences) -> None:
    with session_factory() as session:
        annotations = [
            Annotation(
                clip_id=clip_id, annotator_id=who, time_s=time_s, subject="a person", sentence=text
            )
            for who, text, time_s in sentences
        ]
        session.add(
            Segment(
                clip_id=clip_id,
                start_frame=start_frame,
                end_frame=end_frame,
                annotations=annotations,
            )
        )
        session.commit()


def _seed(session_factory, settings) -> int:
    """3 actions x 4 synthetic clips, 3 sentences each (whole clips and inner segments)."""
    rng = np.random.default_rng(11)
    annotators = [make_user(session_factory, "annotator")[0] for _ in range(3)]
    n_segments = 0
    for action in ("walk", "wave", "squat"):
        phrasings = DEMO_SENTENCES[action]
        for take in range(4):
            clip_id, n_frames = _add_clip(
                session_factory, settings, action, rng, name=f"{action} take {take}.bvh"
            )
            start, end = (0, n_frames) if take % 2 == 0 else (3, n_frames - 4)
            sentences = [
                (who.id, phrasings[(take + i) % len(phrasings)], 0.3 * i)
                for i, who in enumerate(annotators)
            ]
            _add_segment(session_factory, clip_id, start, end, sentences)
            n_segments += 1
    return n_segments


def _export(settings, *args: str) -> subprocess.CompletedProcess[str]:
    """``motionscribe export`` as an admin runs it on the server, on the test's database."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env["DATABASE_URL"] = settings.resolved_database_url
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2])
    return subprocess.run(
        [sys.executable, "-m", "app.cli", "export", "--data-dir", str(settings.data_dir), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_export_folder_round_trips_through_train_and_evaluate(
    client, session_factory, settings, tmp_path, capsys
):
    n_segments = _seed(session_factory, settings)
    out = tmp_path / "dataset"
    done = _export(settings, "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert f"exported {3 * n_segments} (segment, sentence) pairs to {out}" in done.stdout
    assert sorted(p.name for p in out.iterdir()) == ["README.txt", "clips", "pairs.csv"]

    # The same CSV as the admin's download, and each clip it names is there, byte for byte.
    _, admin = make_user(session_factory, "admin")
    download = client.get(CSV_URL, headers=admin)
    assert download.status_code == 200
    pairs = out / "pairs.csv"
    assert pairs.read_bytes() == download.content
    rows = list(csv.DictReader(io.StringIO(download.text)))
    named = {r["clip"] for r in rows}
    assert named == {p.relative_to(out).as_posix() for p in (out / "clips").iterdir()}
    assert "clips/1-walk_take_0.bvh" in named
    with session_factory() as session:
        for clip in session.query(Clip):
            exported = out / "clips" / f"{clip.id}-{clip.name.replace(' ', '_')}"
            assert exported.read_bytes() == (settings.media_dir / clip.bvh_path).read_bytes()
    assert len(read_pairs(pairs)) == n_segments

    capsys.readouterr()
    model = tmp_path / "model.msm"
    args = ["--clips", str(out), "--annotations", str(pairs), "-q"]
    assert main(["train", *args, "--out", str(model)]) == 0, capsys.readouterr().err
    assert model.is_file() and f"{n_segments} segments" in capsys.readouterr().out
    status = main(["evaluate", *args, "--test-fraction", "0.25", "-k", "3", "--json"])
    printed = capsys.readouterr().out
    assert status == 0, printed
    default = {r["config"]: r for r in json.loads(printed)}["default"]
    assert default["n_segments"] == 3 and default["n_train_segments"] == 9
    assert default["symbol_accuracy"] >= 2 / 3


def test_export_folder_refuses_and_leaves_nothing_half_written(session_factory, settings, tmp_path):
    _seed(session_factory, settings)

    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "notes.txt").write_text("mine")
    done = _export(settings, "--out", str(taken))
    assert done.returncode == 1
    assert "already exists and is not an empty folder" in done.stderr
    assert [p.name for p in taken.iterdir()] == ["notes.txt"]

    bad = _export(settings, "--out", str(tmp_path / "x"), "--status", "approved,maybe")
    assert bad.returncode == 1 and "status maybe is not one of" in bad.stderr

    # A clip's BVH gone from the media directory: no folder, no partial one beside it.
    with session_factory() as session:
        clip = session.query(Clip).order_by(Clip.id.desc()).first()
        assert clip is not None
        (settings.media_dir / clip.bvh_path).unlink()
    before = sorted(p.name for p in tmp_path.iterdir())
    missing = _export(settings, "--out", str(tmp_path / "out"))
    assert missing.returncode == 1
    assert f"clip {clip.id}'s BVH is missing from the media directory" in missing.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before

    empty = tmp_path / "empty"
    empty.mkdir()
    no_db = _export(settings, "--out", str(empty))
    assert no_db.returncode == 1  # the clip is still missing; the empty folder stays empty
    assert list(empty.iterdir()) == []


def test_export_without_a_database_says_which_data_dir(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.pop("DATABASE_URL", None)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2])
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "export", "--data-dir", str(tmp_path / "typo"),
         "--out", str(tmp_path / "out")],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 1
    assert "no database in" in done.stderr and "--data-dir" in done.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "typo").exists()
