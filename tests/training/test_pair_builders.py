"""The scripts that turn the shared datasets into pairs files feed straight into read_pairs."""

import sys
from collections import Counter

from app.training.dataset import read_pairs
from tests.utils import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "scripts"))

import build_pairs_bandai  # noqa: E402
import build_pairs_cmu  # noqa: E402


def test_build_pairs_bandai_holds_out_whole_styles(shared_data, tmp_path, capsys):
    out = tmp_path / "bandai.csv"
    assert build_pairs_bandai.main([str(shared_data / "bandai-1"), "-o", str(out)]) == 0
    segments = read_pairs(out, split_column="split")
    assert len(segments) == 174 and all(len(s.sentences) == 4 for s in segments)
    test_clips = {s.clip for s in segments if s.split == "test"}
    assert test_clips and all(
        any(f"_{style}_" in clip for style in build_pairs_bandai.TEST_STYLES) for clip in test_clips
    )
    labels = Counter(s.label for s in segments)
    assert labels["walk"] == 30 and labels["bow"] == 15
    assert any(s.sentences.count("A person bows.") >= 1 for s in segments if s.label == "bow")


def test_build_pairs_bandai_names_unknown_actions_and_styles(tmp_path, capsys):
    data = tmp_path / "data"
    data.mkdir()
    (data / "dataset-2_raise-up-hands_elderly_001.bvh").write_text("HIERARCHY\n")
    out = tmp_path / "pairs.csv"
    assert build_pairs_bandai.main([str(data), "-o", str(out), "--agreement", "0"]) == 0
    (segment,) = read_pairs(out)
    assert segment.label == "raise-up-hands"
    assert all("raise up hands" in s for s in segment.sentences)


def test_build_pairs_cmu_holds_out_subject_seven(shared_data, tmp_path, capsys):
    out = tmp_path / "cmu.csv"
    assert build_pairs_cmu.main([str(shared_data / "cmu"), "-o", str(out)]) == 0
    segments = read_pairs(out, split_column="split")
    test = [s for s in segments if s.split == "test"]
    assert test and all(s.clip.startswith("007_") for s in test)
    assert not any(s.clip.startswith("007_") and s.split == "train" for s in segments)
    assert {s.label for s in test} == {"walks forward"}
