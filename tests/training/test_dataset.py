import pytest

from app.errors import InvalidInput
from app.training.dataset import read_pairs

HEADER = "clip,start_s,end_s,sentence,annotator,split\n"


def write(tmp_path, body, header=HEADER):
    path = tmp_path / "pairs.csv"
    path.write_text(header + body)
    return path


def test_read_pairs_groups_rows_into_segments(tmp_path):
    path = write(
        tmp_path,
        "a.bvh,0,2.5,A person walks.,x,train\n"
        "a.bvh,0,2.5,  He   walks. ,y,train\n"
        "a.bvh,2.5,,He stops.,x,test\n"
        "b.bvh,,,Someone waves.,x,train\n",
    )
    segments = read_pairs(path, split_column="split")
    assert [s.key for s in segments] == [
        ("a.bvh", 0.0, 2.5),
        ("a.bvh", 2.5, None),
        ("b.bvh", None, None),
    ]
    assert segments[0].sentences == ["A person walks.", "He walks."]
    assert [s.split for s in segments] == ["train", "test", "train"]


def test_read_pairs_rejects_missing_column(tmp_path):
    path = write(tmp_path, "a.bvh,hello\n", header="clip,sentence\n")
    with pytest.raises(InvalidInput, match="missing required column.*start_s, end_s"):
        read_pairs(path)


@pytest.mark.parametrize(
    ("row", "message"),
    [
        ("a.bvh,x,2,A person walks.,u,train\n", "line 2: start_s 'x' is not a number"),
        ("a.bvh,3,2,A person walks.,u,train\n", "line 2: end_s 2.0 is not after start_s 3.0"),
        ("a.bvh,-1,2,A person walks.,u,train\n", "line 2: start_s must be a finite time"),
        ("a.bvh,0,nan,A person walks.,u,train\n", "line 2: end_s must be a finite time"),
        ("a.bvh,0,2,   ,u,train\n", "line 2: empty sentence"),
        (",0,2,A person walks.,u,train\n", "line 2: empty clip"),
        ("a.bvh,0,2,A person walks.,u,validation\n", "line 2: split must be train or test"),
    ],
)
def test_read_pairs_rejects_bad_row(tmp_path, row, message):
    with pytest.raises(InvalidInput, match=message):
        read_pairs(write(tmp_path, row), split_column="split")


def test_read_pairs_rejects_conflicting_split(tmp_path):
    path = write(tmp_path, "a.bvh,,,A person walks.,u,train\na.bvh,,,He walks.,v,test\n")
    with pytest.raises(InvalidInput, match="line 3: segment of a.bvh is split 'test'"):
        read_pairs(path, split_column="split")


def test_read_pairs_rejects_unknown_split_column(tmp_path):
    with pytest.raises(InvalidInput, match="no column 'fold'"):
        read_pairs(write(tmp_path, "a.bvh,,,A person walks.,u,train\n"), split_column="fold")


def test_read_pairs_rejects_empty_and_binary(tmp_path):
    with pytest.raises(InvalidInput, match="no rows"):
        read_pairs(write(tmp_path, ""))
    path = tmp_path / "bin.csv"
    path.write_bytes(HEADER.encode() + b"\xff\xfe\x00junk\n")
    with pytest.raises(InvalidInput, match="not UTF-8"):
        read_pairs(path)
    with pytest.raises(InvalidInput, match="cannot read"):
        read_pairs(tmp_path / "absent.csv")
