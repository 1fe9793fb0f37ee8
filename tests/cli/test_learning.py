"""End to end through the motionscribe command: real clips in, sentences out."""

import csv
import json
import shutil

import numpy as np
import pytest

from app.cli.main import main
from tests.utils import written_with_subject

ACTIONS = ("walk", "bow", "byebye", "run")
TRAIN_STYLES = ("normal", "happy", "sad", "proud", "tired")
TEST_STYLE = "old"
SENTENCES = {
    "walk": ("A person walks forward.", "He is walking forward."),
    "bow": ("A person bows politely.", "He bows."),
    "byebye": ("A person waves both hands.", "He waves goodbye with both hands."),
    "run": ("A person runs forward.", "He is running."),
}


@pytest.fixture(scope="module")
def bandai_subset(shared_data, tmp_path_factory):
    """A small pairs.csv over real Bandai clips: 4 actions x 5 training styles + 1 test style."""
    root = tmp_path_factory.mktemp("bandai")
    rows = []
    for action in ACTIONS:
        for style in (*TRAIN_STYLES, TEST_STYLE):
            name = f"dataset-1_{action}_{style}_001.bvh"
            assert (shared_data / "bandai-1" / name).is_file(), name
            for sentence in SENTENCES[action]:
                rows.append(
                    {
                        "clip": name,
                        "start_s": "",
                        "end_s": "",
                        "sentence": sentence,
                        "split": "test" if style == TEST_STYLE else "train",
                        "label": action,
                    }
                )
    pairs = root / "pairs.csv"
    with pairs.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    train_pairs = root / "train.csv"
    with train_pairs.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(r for r in rows if r["split"] == "train")
    return {"clips": shared_data / "bandai-1", "pairs": pairs, "train": train_pairs, "root": root}


@pytest.mark.slow
def test_train_and_describe_held_out_clip(bandai_subset, capsys):
    model = bandai_subset["root"] / "model.msm"
    code = main(
        [
            "train",
            "--clips",
            str(bandai_subset["clips"]),
            "--annotations",
            str(bandai_subset["train"]),
            "--out",
            str(model),
            "--jobs",
            "2",
            "-q",
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert "motion symbols" in capsys.readouterr().out
    held_out = bandai_subset["clips"] / f"dataset-1_bow_{TEST_STYLE}_001.bvh"
    assert main(["describe", str(model), str(held_out), "-k", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert len(result["sentences"]) == 3
    assert result["sentences"][0]["text"] in {"a person bows politely", "he bows"}
    assert result["symbols"][0]["log_likelihood"] >= result["symbols"][1]["log_likelihood"]


@pytest.mark.slow
def test_evaluate_reports_both_configs(bandai_subset, capsys):
    code = main(
        [
            "evaluate",
            "--clips",
            str(bandai_subset["clips"]),
            "--annotations",
            str(bandai_subset["pairs"]),
            "--split-column",
            "split",
            "-k",
            "2",
            "--json",
            "-q",
        ]
    )
    assert code == 0, capsys.readouterr().err
    results = {r["config"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(results) == {
        "paper",
        "default",
        "retrieval",
        "retrieval-rocket",
        "retrieval-descriptors",
    }
    assert results["default"]["n_segments"] == len(ACTIONS)
    assert results["default"]["accuracy_at_k"][1] >= results["paper"]["accuracy_at_k"][1]
    assert results["default"]["symbol_accuracy"] >= 0.75
    # The meaning columns, and the peer measured on the same split.
    assert results["default"]["label_accuracy"] >= 0.75
    assert results["default"]["distinct_at_k"] == 1.0
    assert 0.0 <= results["default"]["calibration_error"] <= 1.0
    assert results["retrieval"]["n_segments"] == len(ACTIONS)
    assert results["retrieval"]["calibration_error"] is None


def test_describe_refuses_foreign_model_file(tmp_path, capsys):
    fake = tmp_path / "model.msm"
    fake.write_text("not a model")
    clip = tmp_path / "clip.bvh"
    clip.write_text("HIERARCHY\n")
    assert main(["describe", str(fake), str(clip)]) == 1
    assert "not a MotionScribe model file" in capsys.readouterr().err


def test_train_reports_bad_clip_with_line(bandai_subset, tmp_path, capsys):
    clips = tmp_path / "clips"
    clips.mkdir()
    shutil.copy(bandai_subset["clips"] / "dataset-1_walk_normal_001.bvh", clips / "good.bvh")
    text = (clips / "good.bvh").read_text().splitlines()
    (clips / "bad.bvh").write_text("\n".join(text[:-3] + ["1 2 three"]) + "\n")
    pairs = tmp_path / "pairs.csv"
    pairs.write_text(
        "clip,start_s,end_s,sentence\ngood.bvh,,,A person walks.\nbad.bvh,,,A person walks.\n"
    )
    out = tmp_path / "model.msm"
    code = main(
        ["train", "--clips", str(clips), "--annotations", str(pairs), "--out", str(out), "-q"]
    )
    assert code == 1
    err = capsys.readouterr().err
    assert "bad.bvh" in err and "line" in err
    assert not out.exists(), "a failed training run must not leave a model file"


def test_train_reports_missing_clip(tmp_path, capsys):
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("clip,start_s,end_s,sentence\nabsent.bvh,,,A person walks.\n")
    code = main(
        [
            "train",
            "--clips",
            str(tmp_path),
            "--annotations",
            str(pairs),
            "--out",
            str(tmp_path / "m.msm"),
            "-q",
        ]
    )
    assert code == 1
    assert "clip not found" in capsys.readouterr().err


def test_train_on_an_exported_csv_without_its_clips_points_to_the_export(tmp_path, capsys):
    # The service's CSV names clips/<id>-<name>.bvh; the media folder holds them by hash.
    pairs = tmp_path / "dataset.csv"
    pairs.write_text("clip,start_s,end_s,sentence\nclips/7-walk.bvh,,,A person walks.\n")
    out = str(tmp_path / "m.msm")
    code = main(["train", "--clips", str(tmp_path), "--annotations", str(pairs), "--out", out])
    assert code == 1
    err = capsys.readouterr().err
    assert "clip not found" in err and "motionscribe export --out DIR" in err


@pytest.mark.slow
def test_describe_loads_no_training_stack(bandai_subset, tmp_path):
    """One describe must not import what only training needs (2-3 s of imports)."""
    import subprocess
    import sys

    model = tmp_path / "model.msm"
    assert main(["train", "--clips", str(bandai_subset["clips"]), "--annotations",
                 str(bandai_subset["train"]), "--out", str(model), "-q"]) == 0  # fmt: skip
    clip = bandai_subset["clips"] / f"dataset-1_walk_{TEST_STYLE}_001.bvh"
    probe = (
        "import sys, json; from app.cli.main import main; "
        f"code = main(['describe', {str(model)!r}, {str(clip)!r}, '--json']); "
        "heavy = sorted(m for m in ('hmmlearn', 'sklearn', 'numba', 'joblib', 'scipy.stats', "
        "'scipy.optimize', 'scipy.ndimage', 'dask') if m in sys.modules); "
        "print(json.dumps(heavy)); sys.exit(code)"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    described, heavy = done.stdout.strip().splitlines()
    assert json.loads(described)["sentences"]
    assert json.loads(heavy) == []


def test_describe_many_clips_one_json_line_each(tmp_path, capsys):
    from app.demo import dataset as demo_data
    from app.demo.synthetic import make_clip

    pairs = demo_data.write_demo_dataset(tmp_path / "demo", n_clips_per_action=3, seed=1)
    model = tmp_path / "demo.msm"
    assert main(["train", "--clips", str(tmp_path / "demo" / "clips"), "--annotations",
                 str(pairs), "--out", str(model), "-q"]) == 0  # fmt: skip
    rng = np.random.default_rng(4)
    walk, wave = tmp_path / "walk.bvh", tmp_path / "wave.bvh"
    walk.write_text(make_clip("walk", rng=rng, duration_s=3.0))
    wave.write_text(make_clip("wave", rng=rng, duration_s=3.0))
    broken = tmp_path / "broken.bvh"
    broken.write_text("HIERARCHY\nROOT x\n")
    capsys.readouterr()
    code = main(["describe", str(model), str(walk), str(broken), str(wave), "--json",
                 "--subject", "she", "-k", "2"])  # fmt: skip
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert code == 1  # one clip failed
    assert [line["clip"] for line in lines] == [str(walk), str(broken), str(wave)]
    assert "error" in lines[1] and "line" in lines[1]["error"]
    for line in (lines[0], lines[2]):
        assert len(line["sentences"]) == 2
        assert all(written_with_subject(s["text"], "she") for s in line["sentences"])
        assert all(0 <= s["probability"] <= 1 for s in line["sentences"])
        assert isinstance(line["not_sure"], bool)
