"""`motionscribe import`: a dataset folder in, dry run first, on the embedded default."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

from app.cli.main import main
from app.config import get_settings
from app.demo.synthetic import make_clip


@pytest.fixture()
def data_dir(tmp_path, monkeypatch):
    monkeypatch.delenv("DATABASE_URL", raising=False)
    monkeypatch.setenv("MOTIONSCRIBE_DATA_DIR", str(tmp_path / "unused"))
    yield tmp_path / "data"
    get_settings.cache_clear()


def kit_folder(root):
    """A KIT Motion-Language folder with a BVH beside each motion's annotations."""
    folder = root / "kit"
    folder.mkdir()
    rng = np.random.default_rng(4)
    for motion_id, action, sentences in (
        ("00001", "walk", ["A person walks forward.", "Someone walks straight ahead."]),
        ("00002", "squat", ["A person squats down.", "Someone bends the knees."]),
    ):
        (folder / f"{motion_id}_annotations.json").write_text(json.dumps(sentences))
        (folder / f"{motion_id}_meta.json").write_text(json.dumps({"nb_annotations": 2}))
        (folder / f"{motion_id}.bvh").write_text(make_clip(action, rng=rng))
    return folder


def rows(data_dir, sql):
    with sqlite3.connect(data_dir / "motionscribe.db") as db:
        return db.execute(sql).fetchall()


def test_import_a_kit_folder_dry_run_then_commit(data_dir, tmp_path, capsys):
    assert main(["migrate", "--data-dir", str(data_dir)]) == 0
    folder = kit_folder(tmp_path)
    args = ["import", str(folder), "--format", "kit", "--data-dir", str(data_dir)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "dry run, nothing written" in out and "run again with --commit" in out
    assert "clips created from the archive  2" in out and "sentences new" in out
    assert rows(data_dir, "SELECT count(*) FROM annotations") == [(0,)]

    assert main([*args, "--commit", "--namespace", "kitml"]) == 0
    out = capsys.readouterr().out
    assert "kit (kit): imported" in out
    assert rows(data_dir, "SELECT count(*) FROM annotations") == [(4,)]
    assert rows(data_dir, "SELECT DISTINCT source FROM annotations") == [("kit:kit",)]
    assert rows(data_dir, "SELECT name, is_active FROM users") == [("kitml:unknown", 0)]
    # Twice is once.
    assert main([*args, "--commit", "--namespace", "kitml"]) == 0
    assert "sentences already here          4" in capsys.readouterr().out
    assert rows(data_dir, "SELECT count(*) FROM annotations") == [(4,)]


def test_import_errors_say_why_and_exit_1(data_dir, tmp_path, capsys):
    assert main(["migrate", "--data-dir", str(data_dir)]) == 0
    empty = tmp_path / "empty"
    empty.mkdir()
    code = main(["import", str(empty), "--format", "kit", "--data-dir", str(data_dir)])
    assert code == 1
    assert "holds no KIT <id>_annotations.json" in capsys.readouterr().err
    missing = tmp_path / "nope.zip"
    assert main(["import", str(missing), "--format", "kit", "--data-dir", str(data_dir)]) == 1
    assert "neither a file nor a folder" in capsys.readouterr().err
