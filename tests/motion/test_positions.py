"""Joint-position arrays (HumanML3D's .npy) as motions: exact forward kinematics, clear errors."""

from __future__ import annotations

import io

import numpy as np
import pytest

from app.demo.synthetic import make_motion
from app.motion.bvh import parse_bvh, write_bvh
from app.motion.features import FeatureConfig, extract_features
from app.motion.positions import (
    HUMANML3D_JOINTS,
    PositionsError,
    positions_to_motion,
    read_npy,
)
from app.motion.skeleton import forward_kinematics, map_key_joints
from tests.utils.motion import humanml3d_array


def npy(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def test_the_motion_of_an_array_gives_back_its_positions_and_survives_a_bvh_file():
    array = humanml3d_array(make_motion("walk", rng=np.random.default_rng(1), duration_s=3.0))
    motion = positions_to_motion(read_npy(npy(array)))
    assert motion.fps == 20.0 and motion.n_frames == len(array)
    again = parse_bvh(write_bvh(motion, precision=9).encode())
    names = [j.name for j in again.joints]
    positions, _ = forward_kinematics(again)
    order = [names.index(n) for n in HUMANML3D_JOINTS]
    np.testing.assert_allclose(positions[:, order], array, atol=1e-5)
    # Our key joints are found among SMPL's names.
    assert set(map_key_joints(again.joint_names)) >= {"pelvis", "l_wrist", "r_ankle", "head"}


def test_features_of_the_array_match_those_of_the_bvh_it_came_from():
    """Every descriptor is computed from positions, so the array (other rig, 20 fps, metres)
    gives the BVH's features up to the resampling."""
    source = make_motion("squat", rng=np.random.default_rng(2), duration_s=4.0)
    config = FeatureConfig()
    from_bvh = extract_features(source, config)
    from_array = extract_features(positions_to_motion(humanml3d_array(source)), config)
    n = min(len(from_bvh), len(from_array))
    error = np.abs(from_bvh[:n] - from_array[:n])
    scale = np.abs(from_bvh[:n]).max(axis=0) + 1e-6
    assert float(np.median(error / scale)) < 0.05


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"not numpy", "not a NumPy .npy file"),
        (npy(np.zeros((10, 21, 3))), "frames x 22 x 3"),
        (npy(np.zeros((1, 22, 3))), "need at least 2"),
        (npy(np.array([{"a": 1}], dtype=object)), "it holds Python objects"),
        (npy(np.full((3, 22, 3), np.nan)), "frame 0, joint pelvis: not a finite number"),
        (npy(np.zeros((3, 22, 3), dtype=np.complex64)), "not real numbers"),
    ],
)
def test_bad_arrays_say_why(data, message):
    with pytest.raises(PositionsError, match=message):
        read_npy(data)


def test_the_frame_limit_is_checked():
    with pytest.raises(PositionsError, match="the limit is 5"):
        read_npy(npy(np.zeros((6, 22, 3))), max_frames=5)


@pytest.mark.shared_data
@pytest.mark.parametrize(
    "clip",
    [
        "bandai-1/dataset-1_kick_normal_001.bvh",
        "bandai-1/dataset-1_bow_old_001.bvh",
        "cmu/002_01.bvh",
    ],
)
def test_real_clips_as_arrays_keep_their_features(shared_data, clip):
    """Real motion capture of two rigs (Bandai at 30 fps, CMU's iClone retarget at 60 fps) made
    into HumanML3D arrays (22 joints, 20 fps): the array's features follow the BVH's."""
    from app.motion.bvh import read_bvh

    source = read_bvh(shared_data / clip)
    config = FeatureConfig()
    from_bvh = extract_features(source, config)
    from_array = extract_features(positions_to_motion(humanml3d_array(source)), config)
    n = min(len(from_bvh), len(from_array))
    error = np.abs(from_bvh[:n] - from_array[:n])
    scale = np.abs(from_bvh[:n]).max(axis=0) + 1e-6
    print(f"{clip}: median relative error {np.median(error / scale):.4f}")
    assert float(np.median(error / scale)) < 0.05
