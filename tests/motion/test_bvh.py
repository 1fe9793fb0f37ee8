"""BVH reader: the two real rigs, every malformed case naming its line, and a corruption fuzz."""

from __future__ import annotations

import io
import pickle

import numpy as np
import pytest

from app.motion.bvh import BVHParseError, Joint, Motion, parse_bvh, read_bvh, write_bvh

# Line numbers matter: the malformed cases below point at them.
SMALL_LINES = [
    "HIERARCHY",  # 1
    "ROOT Hips",  # 2
    "{",  # 3
    "  OFFSET 0 90 0",  # 4
    "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",  # 5
    "  JOINT Chest",  # 6
    "  {",  # 7
    "    OFFSET 0 10 0",  # 8
    "    CHANNELS 3 Zrotation Xrotation Yrotation",  # 9
    "    End Site",  # 10
    "    {",  # 11
    "      OFFSET 0 5 0",  # 12
    "    }",  # 13
    "  }",  # 14
    "}",  # 15
    "MOTION",  # 16
    "Frames: 2",  # 17
    "Frame Time: 0.0333333",  # 18
    "1 90 2 10 20 30 4 5 6",  # 19
    "1.5 91 2.5 11 21 31 -4 -5 -6",  # 20
]
SMALL = "\n".join(SMALL_LINES) + "\n"


def small_with(replacements: dict[int, str | None], extra: tuple[str, ...] = ()) -> str:
    """SMALL with 1-based lines replaced (None deletes the line) and lines appended."""
    lines = [replacements.get(i, text) for i, text in enumerate(SMALL_LINES, start=1)]
    return "\n".join([t for t in lines if t is not None] + list(extra)) + "\n"


def assert_parse_error(text: str | bytes, line: int, *fragments: str) -> BVHParseError:
    with pytest.raises(BVHParseError) as info:
        parse_bvh(text)
    error = info.value
    assert error.line == line, str(error)
    assert str(error).startswith(f"line {line}: "), str(error)
    for fragment in fragments:
        assert fragment in str(error), str(error)
    return error


# ---------------------------------------------------------------------------------------------
# Valid input


def test_parse_bvh_small_structure() -> None:
    motion = parse_bvh(SMALL)
    assert motion.joint_names == ("Hips", "Chest", "Chest_End")
    assert [j.parent for j in motion.joints] == [-1, 0, 1]
    assert [j.is_end_site for j in motion.joints] == [False, False, True]
    assert motion.channel_offsets == (0, 6, 9)
    assert motion.frames.shape == (2, 9)
    assert motion.frames.dtype == np.float64
    np.testing.assert_array_equal(motion.joints[1].offset, [0, 10, 0])
    assert motion.n_frames == 2
    assert motion.fps == pytest.approx(30.0, rel=1e-5)
    assert motion.duration_s == pytest.approx(2 * 0.0333333)
    np.testing.assert_array_equal(motion.channel_values(1, "Xrotation"), [5, -5])
    np.testing.assert_array_equal(motion.channel_values("Hips", "yposition"), [90, 91])
    assert motion.joint_index("Chest") == 1


def test_parse_bvh_frames_read_only() -> None:
    motion = parse_bvh(SMALL)
    with pytest.raises(ValueError, match="read-only"):
        motion.frames[0, 0] = 1.0


def test_joint_index_unknown_name() -> None:
    with pytest.raises(KeyError, match="no joint named 'Neck'"):
        parse_bvh(SMALL).joint_index("Neck")


def test_channel_values_missing_channel() -> None:
    with pytest.raises(KeyError, match="no channel 'Xposition'"):
        parse_bvh(SMALL).channel_values(1, "Xposition")


def test_parse_bvh_crlf_tabs_and_spacing() -> None:
    text = SMALL.replace("\n", "\r\n").replace("  ", "\t").replace("Frame Time: ", "Frame Time:\t")
    text = text.replace("1 90 2", "1   90\t\t2")
    motion = parse_bvh(text)
    np.testing.assert_array_equal(motion.frames, parse_bvh(SMALL).frames)


def test_parse_bvh_str_bytes_and_streams_agree() -> None:
    expected = parse_bvh(SMALL).frames
    np.testing.assert_array_equal(parse_bvh(SMALL.encode()).frames, expected)
    np.testing.assert_array_equal(read_bvh(io.BytesIO(SMALL.encode())).frames, expected)
    np.testing.assert_array_equal(read_bvh(io.StringIO(SMALL)).frames, expected)


def test_parse_bvh_any_channel_order_and_root_rotation_only() -> None:
    text = small_with({5: "  CHANNELS 3 yrotation XROTATION Zrotation"}).replace(
        "1 90 2 10 20 30", "10 20 30"
    )
    text = text.replace("1.5 91 2.5 11 21 31", "11 21 31")
    motion = parse_bvh(text)
    assert motion.joints[0].channels == ("Yrotation", "Xrotation", "Zrotation")
    np.testing.assert_array_equal(motion.channel_values(0, "Zrotation"), [30, 31])


def test_parse_bvh_root_without_channels() -> None:
    text = small_with({5: None}).replace("1 90 2 10 20 30 ", "").replace("1.5 91 2.5 11 21 31 ", "")
    motion = parse_bvh(text)
    assert motion.joints[0].channels == ()
    assert motion.channel_offsets == (0, 0, 3)
    assert motion.frames.shape == (2, 3)


def test_parse_bvh_zero_frames_is_empty_motion() -> None:
    motion = parse_bvh(small_with({17: "Frames: 0", 19: None, 20: None}))
    assert motion.frames.shape == (0, 9)
    assert motion.duration_s == 0.0


def test_parse_bvh_blank_lines_and_no_final_newline() -> None:
    text = small_with({}, extra=("", "  ", "")).replace("\n1.5", "\n\n1.5")
    assert parse_bvh(text).n_frames == 2
    assert parse_bvh(SMALL.rstrip("\n")).n_frames == 2


def test_parse_bvh_end_site_names_unique() -> None:
    text = small_with({6: "  JOINT Chest_End"})
    names = parse_bvh(text).joint_names
    assert names == ("Hips", "Chest_End", "Chest_End_End")
    # A real joint named like an End Site keeps its name; the End Site gets a suffix.
    lines = [*SMALL_LINES[:9], "    JOINT Chest_End", "    {", "      OFFSET 0 1 0"]
    lines += ["      CHANNELS 1 Zrotation", "    }", *SMALL_LINES[9:18]]
    lines += ["1 90 2 10 20 30 4 5 6 7", "1 90 2 10 20 30 4 5 6 7"]
    motion = parse_bvh("\n".join(lines))
    assert motion.joint_names == ("Hips", "Chest", "Chest_End", "Chest_End2")


def test_read_bvh_bandai_rig(shared_data) -> None:
    path = shared_data / "bandai-1" / "dataset-1_walk_normal_001.bvh"
    motion = read_bvh(path)
    assert len(motion.joints) == 27  # 22 joints + 5 End Sites
    assert sum(j.is_end_site for j in motion.joints) == 5
    assert motion.joint_names[:3] == ("joint_Root", "Hips", "Spine")
    assert "Toes_R" in motion.joint_names and "Hand_L" in motion.joint_names
    assert all(len(j.channels) == 6 for j in motion.joints if not j.is_end_site)
    assert motion.frames.shape == (195, 132)
    assert motion.fps == pytest.approx(30.0, rel=1e-4)
    data_rows = path.read_text().split("Frame Time:")[1].strip().splitlines()[1:]
    assert len(data_rows) == motion.n_frames
    np.testing.assert_allclose(motion.frames[-1], [float(v) for v in data_rows[-1].split()])


def test_read_bvh_cmu_rig(shared_data) -> None:
    path = shared_data / "cmu" / "002_01.bvh"
    motion = read_bvh(path)
    assert len(motion.joints) == 142  # 101 joints + 41 End Sites
    assert motion.joints[0].channels == (
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Yrotation",
        "Xrotation",
    )
    assert all(len(j.channels) == 3 for j in motion.joints[1:] if not j.is_end_site)
    assert motion.frames.shape == (171, 6 + 3 * 100)
    assert motion.fps == pytest.approx(60.0, rel=1e-4)
    assert "CC_Base_L_Thigh" in motion.joint_names


def test_write_bvh_round_trip_small() -> None:
    motion = parse_bvh(SMALL)
    again = parse_bvh(write_bvh(motion))
    assert again.joint_names == motion.joint_names
    assert [j.channels for j in again.joints] == [j.channels for j in motion.joints]
    np.testing.assert_array_equal(again.frames, motion.frames)
    assert again.frame_time == motion.frame_time


def test_write_bvh_exact_with_17_digits(rng) -> None:
    motion = parse_bvh(SMALL)
    frames = rng.normal(0, 100, (5, 9))
    noisy = Motion(motion.joints, 1 / 60, frames, motion.channel_offsets)
    np.testing.assert_array_equal(parse_bvh(write_bvh(noisy, precision=17)).frames, frames)


def test_motion_rejects_inconsistent_construction() -> None:
    motion = parse_bvh(SMALL)
    with pytest.raises(ValueError, match="shape"):
        Motion(motion.joints, 0.1, np.zeros((2, 8)), motion.channel_offsets)
    with pytest.raises(ValueError, match="channel_offsets"):
        Motion(motion.joints, 0.1, np.zeros((2, 9)), (0, 3, 9))
    with pytest.raises(ValueError, match="finite"):
        Motion(motion.joints, 0.1, np.full((2, 9), np.nan), motion.channel_offsets)
    with pytest.raises(ValueError, match="frame_time"):
        Motion(motion.joints, 0.0, np.zeros((2, 9)), motion.channel_offsets)
    with pytest.raises(ValueError, match="offset"):
        Joint("A", -1, np.zeros(2), ())


def test_bvh_parse_error_pickles() -> None:
    error = BVHParseError("expected 9 values, got 8", 20)
    again = pickle.loads(pickle.dumps(error))
    assert (again.line, str(again)) == (20, "line 20: expected 9 values, got 8")


# ---------------------------------------------------------------------------------------------
# Malformed input: one test per case, each naming the line


def test_parse_bvh_empty_file() -> None:
    assert_parse_error("", 1, "empty file")
    assert_parse_error(" \n\n", 1, "empty file")


def test_parse_bvh_truncated_hierarchy() -> None:
    text = "\n".join(SMALL_LINES[:9]) + "\n"
    assert_parse_error(text, 9, "unexpected end of file", "Chest")


def test_parse_bvh_truncated_before_frames() -> None:
    text = "\n".join(SMALL_LINES[:16]) + "\n"
    assert_parse_error(text, 16, "unexpected end of file", "Frames")


def test_parse_bvh_truncated_motion_rows() -> None:
    text = "\n".join(SMALL_LINES[:19]) + "\n"
    assert_parse_error(text, 19, "Frames: 2", "only 1 data rows")


def test_parse_bvh_truncated_mid_row() -> None:
    assert_parse_error(SMALL[: SMALL.index("2.5 11")], 20, "expected 9 values, got 2")


def test_parse_bvh_unbalanced_extra_brace() -> None:
    assert_parse_error(small_with({16: "}"}, extra=()), 16, "unbalanced '}'")


def test_parse_bvh_unbalanced_missing_brace() -> None:
    assert_parse_error(small_with({14: None}), 15, "MOTION inside joint 'Hips'", "missing '}'")


def test_parse_bvh_unknown_keyword() -> None:
    assert_parse_error(small_with({8: "    OFSET 0 10 0"}), 8, "unknown keyword 'OFSET'")


def test_parse_bvh_channel_count_mismatch() -> None:
    text = small_with({5: "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation"})
    assert_parse_error(text, 5, "CHANNELS 6", "lists 5")


def test_parse_bvh_unknown_channel_name() -> None:
    assert_parse_error(
        small_with({9: "CHANNELS 3 Zrotation Xrotation Wrotation"}), 9, "'Wrotation'"
    )


def test_parse_bvh_row_too_few_values() -> None:
    assert_parse_error(small_with({20: "1 2 3 4 5 6 7 8"}), 20, "expected 9 values, got 8")


def test_parse_bvh_row_too_many_values() -> None:
    assert_parse_error(small_with({19: "1 2 3 4 5 6 7 8 9 10"}), 19, "expected 9 values, got 10")


def test_parse_bvh_compensating_row_widths() -> None:
    # Same total count as a valid table: only a per-row check notices.
    text = small_with({19: "1 2 3 4 5 6 7 8 9 10", 20: "1 2 3 4 5 6 7 8"})
    assert_parse_error(text, 19, "expected 9 values, got 10")


def test_parse_bvh_non_numeric_value() -> None:
    assert_parse_error(
        small_with({20: "1 2 3 4 abc 6 7 8 9"}), 20, "non-numeric", "'abc'", "column 5"
    )
    assert_parse_error(small_with({19: "1 2 3 4 5 6 7 8 9x"}), 19, "'9x'")
    assert_parse_error(small_with({19: "1 2 3 4 5 6 7 8 1,5"}), 19, "'1,5'")


def test_parse_bvh_non_numeric_offset() -> None:
    assert_parse_error(small_with({12: "      OFFSET 0 five 0"}), 12, "OFFSET", "'five'")


@pytest.mark.parametrize("token", ["nan", "NaN", "inf", "-inf", "1e999"])
def test_parse_bvh_non_finite_value(token: str) -> None:
    assert_parse_error(
        small_with({20: f"1 2 3 4 5 6 7 {token} 9"}), 20, "column 8", "Chest.Xrotation"
    )


@pytest.mark.parametrize("value", ["0", "-0.033", "0.000001", "11", "1e9"])
def test_parse_bvh_bad_frame_time(value: str) -> None:
    assert_parse_error(small_with({18: f"Frame Time: {value}"}), 18, "Frame Time", value)


def test_parse_bvh_non_numeric_frame_time() -> None:
    assert_parse_error(small_with({18: "Frame Time: fast"}), 18, "Frame Time must be a number")


def test_parse_bvh_frames_missing() -> None:
    assert_parse_error(small_with({17: None}), 18, "expected 'Frames: <n>'")


def test_parse_bvh_frames_negative() -> None:
    assert_parse_error(small_with({17: "Frames: -2"}), 17, "Frames must be >= 0")


def test_parse_bvh_frames_not_integer() -> None:
    assert_parse_error(small_with({17: "Frames: 2.5"}), 17, "whole number")


def test_parse_bvh_more_rows_than_frames() -> None:
    text = small_with({}, extra=("1 2 3 4 5 6 7 8 9",))
    assert_parse_error(text, 21, "more data rows than 'Frames: 2' (line 17)")
    assert_parse_error(small_with({17: "Frames: 0"}), 19, "more data rows than 'Frames: 0'")


def test_parse_bvh_fewer_rows_than_frames() -> None:
    assert_parse_error(small_with({17: "Frames: 5"}), 20, "'Frames: 5'", "only 2 data rows")


def test_parse_bvh_huge_frames_count_does_not_allocate() -> None:
    assert_parse_error(small_with({17: "Frames: 100000000000000"}), 20, "only 2 data rows")


def test_parse_bvh_binary_junk_in_hierarchy() -> None:
    data = SMALL.encode().replace(b"JOINT Chest", b"JOINT Ch\xff\xfe\x00st")
    assert_parse_error(data, 6, "not UTF-8")


def test_parse_bvh_binary_junk_in_motion() -> None:
    data = SMALL.encode().replace(b"1.5 91", b"1.5 \x89PNG\x00\x01")
    assert_parse_error(data, 20, "not UTF-8")
    data = SMALL.encode().replace(b"1.5 91", b"1.5 9\x001")
    assert_parse_error(data, 20, "non-numeric")


def test_read_bvh_binary_file(tmp_path, rng) -> None:
    path = tmp_path / "junk.bvh"
    path.write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(BVHParseError, match=r"^line \d+: "):
        read_bvh(path)


def test_parse_bvh_duplicate_joint_names() -> None:
    lines = [*SMALL_LINES[:9], "    JOINT Hips", "    {", "      OFFSET 0 1 0", "    }"]
    lines += SMALL_LINES[9:]
    assert_parse_error("\n".join(lines), 10, "duplicate joint name 'Hips'", "line 2")


def test_parse_bvh_missing_hierarchy_keyword() -> None:
    assert_parse_error(small_with({1: "HIERARCHIE"}), 1, "expected HIERARCHY")


def test_parse_bvh_second_root() -> None:
    assert_parse_error(small_with({16: "ROOT Other"}), 16, "more than one ROOT")


def test_parse_bvh_end_site_with_channels() -> None:
    assert_parse_error(small_with({12: "      CHANNELS 1 Zrotation"}), 12, "End Site cannot")


def test_parse_bvh_joint_without_offset() -> None:
    assert_parse_error(small_with({8: None}), 13, "joint 'Chest' (line 6) has no OFFSET")


def test_parse_bvh_no_channels_at_all() -> None:
    text = small_with({5: None, 9: None, 19: "", 20: ""})
    assert_parse_error(text, 14, "no CHANNELS")


def test_parse_bvh_rejects_other_types() -> None:
    with pytest.raises(TypeError, match="str or bytes"):
        parse_bvh(42)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# Fuzz: truncations and byte corruptions never escape as anything but BVHParseError


def test_parse_bvh_fuzz_truncation_and_corruption() -> None:
    seed = 20261214
    rng = np.random.default_rng(seed)
    base = SMALL.encode()
    junk = np.frombuffer(b"{}\n\r\t 0123456789.-+eE:#xX\xff\x00ROOTJOINTEndSite", dtype=np.uint8)
    outcomes = {"ok": 0, "error": 0}
    for case in range(400):
        data = bytearray(base)
        kind = case % 4
        if kind == 0:
            data = data[: int(rng.integers(0, len(data)))]
        elif kind == 1:
            for _ in range(int(rng.integers(1, 4))):
                data[int(rng.integers(0, len(data)))] = int(rng.choice(junk))
        elif kind == 2:
            at = int(rng.integers(0, len(data)))
            del data[at : at + int(rng.integers(1, 12))]
        else:
            at = int(rng.integers(0, len(data)))
            data[at:at] = rng.integers(0, 256, int(rng.integers(1, 8)), dtype=np.uint8).tobytes()
        try:
            motion = parse_bvh(bytes(data))
        except BVHParseError as error:
            assert str(error).startswith(f"line {error.line}: "), (seed, case, str(error))
            outcomes["error"] += 1
        else:
            assert np.isfinite(motion.frames).all()
            outcomes["ok"] += 1
    assert outcomes["error"] > 200 and outcomes["ok"] > 5, outcomes


@pytest.mark.parametrize(
    ("frame_time", "fps"),
    [
        ("0.033333", 30.0),
        ("0.0333333", 30.0),
        ("0.03333333333", 30.0),
        ("0.0083333", 120.0),
        ("0.041667", 24.0),
        ("0.016667", 60.0),
        ("0.0333667", 29.97),
        ("0.01", 100.0),
        ("0.04", 25.0),
        ("0.05", 20.0),
    ],
)
def test_nominal_fps_is_the_rate_the_frame_time_stands_for(frame_time, fps):
    from app.motion.bvh import nominal_fps

    assert nominal_fps(1.0 / float(frame_time)) == fps


def test_nominal_fps_refuses_nonsense():
    from app.motion.bvh import nominal_fps

    with pytest.raises(ValueError, match="positive"):
        nominal_fps(0.0)
