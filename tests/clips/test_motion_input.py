"""The one translation of the motion core's input errors into the app's InvalidInput."""

from __future__ import annotations

import pytest

from app.clips.motion_input import motion_input
from app.errors import InvalidInput
from app.motion.bvh import parse_bvh
from app.motion.skeleton import map_key_joints


def test_a_malformed_bvh_becomes_invalid_input_naming_the_file_and_line():
    with pytest.raises(InvalidInput, match=r"^bad\.bvh: not a valid BVH file: line 3"):
        with motion_input("bad.bvh"):
            parse_bvh(b"HIERARCHY\nROOT Hips\n{\n")


def test_an_unmappable_rig_becomes_invalid_input_with_the_core_message():
    with pytest.raises(InvalidInput) as caught:
        with motion_input("odd.bvh"):
            map_key_joints(["Root", "Thing"])
    assert str(caught.value).startswith("odd.bvh: cannot map key joint(s) spine")
    with pytest.raises(InvalidInput) as unnamed:
        with motion_input():
            map_key_joints(["Root", "Thing"])
    assert str(caught.value) == f"odd.bvh: {unnamed.value}"


def test_any_other_core_error_is_a_bug_and_passes_through():
    with pytest.raises(ValueError, match="a bug") as caught:
        with motion_input("a.bvh"):
            raise ValueError("a bug")
    assert not isinstance(caught.value, InvalidInput)
