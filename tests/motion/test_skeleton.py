"""Forward kinematics (hand-worked references, real rigs) and key-joint mapping."""

from __future__ import annotations

import numpy as np
import pytest

from app.motion.bvh import Joint, Motion, read_bvh
from app.motion.skeleton import (
    KEY_JOINTS,
    RigMappingError,
    bone_path,
    detect_up_axis,
    forward_kinematics,
    map_key_joints,
)

BANDAI_WALK = "bandai-1/dataset-1_walk_normal_001.bvh"
CMU_WALK = "cmu/002_01.bvh"  # the RL_BoneRoot variant of the iClone export
CMU_HIP_ROOT = "cmu/005_01.bvh"  # the CC_Base_Hip-root variant


def two_joint_motion(root_channels: tuple[str, ...], values: list[float], child_offset) -> Motion:
    """Root (given channels, one frame of values) with one child and the child's End Site."""
    joints = (
        Joint("root", -1, np.zeros(3), root_channels),
        Joint("child", 0, np.asarray(child_offset, dtype=float), ()),
        Joint("child_End", 1, np.array([0.0, 0.0, 2.0]), (), is_end_site=True),
    )
    return Motion(
        joints,
        1 / 30,
        np.array([values], dtype=float),
        (0, len(root_channels), 0 + len(root_channels)),
    )


def test_forward_kinematics_two_joints_rotated_90_degrees():
    # Root at (1, 2, 3) turned +90 deg about Z: local +X maps to world +Y, local +Z stays +Z.
    motion = two_joint_motion(
        ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
        [1, 2, 3, 90, 0, 0],
        [1, 0, 0],
    )
    positions, rotations = forward_kinematics(motion)
    assert positions.shape == (1, 3, 3) and rotations.shape == (1, 3, 3, 3)
    np.testing.assert_allclose(positions[0, 0], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(positions[0, 1], [1, 3, 3], atol=1e-12)  # (1,2,3) + (0,1,0)
    np.testing.assert_allclose(positions[0, 2], [1, 3, 5], atol=1e-12)  # End Site: +Z stays +Z
    rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(rotations[0, 0], rz90, atol=1e-12)
    np.testing.assert_allclose(rotations[0, 2], rz90, atol=1e-12)  # tips take the parent's


@pytest.mark.parametrize(
    ("channels", "values", "expected"),
    [
        # R = Rz(90) @ Rx(90): Rx takes (0,1,0) to (0,0,1), which Rz leaves alone.
        (("Zrotation", "Xrotation", "Yrotation"), [90, 90, 0], [0, 0, 1]),
        # R = Rx(90) @ Ry(0) @ Rz(90): Rz takes (0,1,0) to (-1,0,0), which Rx leaves alone.
        (("Xrotation", "Yrotation", "Zrotation"), [90, 0, 90], [-1, 0, 0]),
        # Same angles, Y first: R = Ry(90) @ Rx(90): (0,1,0) -> (0,0,1) -> (1,0,0).
        (("Yrotation", "Xrotation", "Zrotation"), [90, 90, 0], [1, 0, 0]),
    ],
)
def test_forward_kinematics_follows_channel_order(channels, values, expected):
    positions, _ = forward_kinematics(two_joint_motion(channels, values, [0, 1, 0]))
    np.testing.assert_allclose(positions[0, 1], expected, atol=1e-12)


def test_forward_kinematics_vectorises_over_frames():
    angles = np.linspace(-180, 180, 7)
    joints = (
        Joint("root", -1, np.zeros(3), ("Yrotation",)),
        Joint("child", 0, np.array([0.0, 0.0, 1.0]), ()),
    )
    positions, _ = forward_kinematics(Motion(joints, 0.1, angles[:, None], (0, 1)))
    theta = np.deg2rad(angles)
    np.testing.assert_allclose(
        positions[:, 1], np.stack([np.sin(theta), 0 * theta, np.cos(theta)], 1), atol=1e-12
    )


def position_channel_motion(offset, channel_values) -> Motion:
    joints = (
        Joint("root", -1, np.zeros(3), ()),
        Joint("hips", 0, np.asarray(offset, float), ("Xposition", "Yposition", "Zposition")),
        Joint("hips_End", 1, np.zeros(3), (), is_end_site=True),
    )
    return Motion(joints, 0.1, np.asarray(channel_values, float), (0, 0, 3))


def test_forward_kinematics_position_channels_like_offset_replace_it():
    # Bandai style: the channels repeat (or replace) the OFFSET; adding would double the bone.
    motion = position_channel_motion([0, 90, 0], [[0, 90, 0], [5, 91, -400]])
    positions, _ = forward_kinematics(motion)
    np.testing.assert_allclose(positions[:, 1], [[0, 90, 0], [5, 91, -400]])


def test_forward_kinematics_position_channels_near_zero_add_to_offset():
    # iClone style: OFFSET carries the standing height, channels are small displacements.
    motion = position_channel_motion([0, 105, 0], [[0, -2, 1], [3, 1, 50]])
    positions, _ = forward_kinematics(motion)
    np.testing.assert_allclose(positions[:, 1], [[0, 103, 1], [3, 106, 50]])
    forced, _ = forward_kinematics(motion, position_mode="absolute")
    np.testing.assert_allclose(forced[:, 1], [[0, -2, 1], [3, 1, 50]])


def test_forward_kinematics_joint_subset_matches_full():
    motion = two_joint_motion(("Zrotation", "Xrotation"), [30, 40], [1, 2, 3])
    full, full_rot = forward_kinematics(motion)
    part, part_rot = forward_kinematics(motion, joints=[2, 0])
    np.testing.assert_array_equal(part, full[:, [2, 0]])
    np.testing.assert_array_equal(part_rot, full_rot[:, [2, 0]])


def test_forward_kinematics_rejects_bad_arguments():
    motion = two_joint_motion(("Zrotation",), [30], [1, 0, 0])
    with pytest.raises(ValueError, match="position_mode"):
        forward_kinematics(motion, position_mode="sideways")
    with pytest.raises(ValueError, match=r"\[7\]"):
        forward_kinematics(motion, joints=[0, 7])


@pytest.mark.shared_data
@pytest.mark.parametrize("clip", [BANDAI_WALK, CMU_WALK, CMU_HIP_ROOT])
def test_forward_kinematics_real_clip_looks_like_a_standing_person(shared_data, clip):
    motion = read_bvh(shared_data / clip)
    key = map_key_joints(motion.joint_names)
    positions, _ = forward_kinematics(motion)
    y = positions[..., 1]  # both datasets are Y-up
    parents = np.array([j.parent for j in motion.joints])
    # Bones are rigid except those below a joint that carries its own translation.
    rigid = [
        j
        for j in range(1, len(motion.joints))
        if not any(c.endswith("position") for c in motion.joints[j].channels)
    ]
    lengths = np.linalg.norm(positions[:, rigid] - positions[:, parents[rigid]], axis=-1)
    assert np.ptp(lengths, axis=0).max() < 1e-6
    # Bandai's non-root joints repeat their OFFSET in position channels: lengths stay as written.
    hand = key["l_wrist"]
    elbow_to_wrist = np.linalg.norm(positions[:, hand] - positions[:, key["l_elbow"]], axis=-1)
    np.testing.assert_allclose(elbow_to_wrist, np.linalg.norm(motion.joints[hand].offset))
    assert np.all(y[:, key["head"]] > y[:, key["pelvis"]] + 30)  # cm
    assert np.all(y[:, key["pelvis"]] > y[:, key["l_ankle"]] + 50)
    feet = np.minimum(y[:, key["l_ankle"]], y[:, key["r_ankle"]])
    assert -5 < np.median(feet) < 25  # ankles a few cm above a floor at y = 0
    np.testing.assert_array_equal(
        detect_up_axis(positions[:, key["head"]], positions[:, key["l_ankle"]]), [0, 1, 0]
    )


def test_detect_up_axis_z_up():
    head = np.array([[0.1, 0.3, 1.7], [0.2, -0.4, 1.6]])
    feet = np.array([[0.0, 0.0, 0.1], [0.5, 0.0, 0.0]])
    np.testing.assert_array_equal(detect_up_axis(head, feet), [0, 0, 1])
    np.testing.assert_array_equal(detect_up_axis(feet, head), [0, 0, -1])


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("clip", "expected"),
    [
        (
            BANDAI_WALK,
            "Hips Chest Neck Head UpperArm_L UpperArm_R LowerArm_L LowerArm_R Hand_L Hand_R "
            "UpperLeg_L UpperLeg_R LowerLeg_L LowerLeg_R Foot_L Foot_R",
        ),
        (
            CMU_WALK,
            "CC_Base_Pelvis CC_Base_Spine02 CC_Base_NeckTwist01 CC_Base_Head CC_Base_L_Upperarm "
            "CC_Base_R_Upperarm CC_Base_L_Forearm CC_Base_R_Forearm CC_Base_L_Hand CC_Base_R_Hand "
            "CC_Base_L_Thigh CC_Base_R_Thigh CC_Base_L_Calf CC_Base_R_Calf CC_Base_L_Foot "
            "CC_Base_R_Foot",
        ),
    ],
)
def test_map_key_joints_real_rigs(shared_data, clip, expected):
    names = read_bvh(shared_data / clip).joint_names
    mapping = map_key_joints(names)
    assert tuple(mapping) == KEY_JOINTS
    assert [names[i] for i in mapping.values()] == expected.split()


MIXAMO = [
    "mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2", "mixamorig:Neck",
    "mixamorig:Head", "mixamorig:LeftShoulder", "mixamorig:LeftArm", "mixamorig:LeftForeArm",
    "mixamorig:LeftHand", "mixamorig:RightShoulder", "mixamorig:RightArm",
    "mixamorig:RightForeArm", "mixamorig:RightHand", "mixamorig:LeftUpLeg", "mixamorig:LeftLeg",
    "mixamorig:LeftFoot", "mixamorig:RightUpLeg", "mixamorig:RightLeg", "mixamorig:RightFoot",
]  # fmt: skip
CMU_ASF = [
    "root", "lhipjoint", "lfemur", "ltibia", "lfoot", "rhipjoint", "rfemur", "rtibia", "rfoot",
    "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head", "lclavicle", "lhumerus",
    "lradius", "lwrist", "lhand", "rclavicle", "rhumerus", "rradius", "rwrist", "rhand",
]  # fmt: skip
SMPL = [
    "Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle", "R_Ankle",
    "Spine3", "L_Foot", "R_Foot", "Neck", "L_Collar", "R_Collar", "Head", "L_Shoulder",
    "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand", "R_Hand",
]  # fmt: skip
UNREAL = [
    "root", "pelvis", "spine_01", "spine_02", "spine_03", "clavicle_l", "upperarm_l",
    "lowerarm_l", "hand_l", "clavicle_r", "upperarm_r", "lowerarm_r", "hand_r", "neck_01",
    "head", "thigh_l", "calf_l", "foot_l", "thigh_r", "calf_r", "foot_r",
]  # fmt: skip


@pytest.mark.parametrize(
    ("names", "expected"),
    [
        # The clavicle ("LeftShoulder") must not be taken for the shoulder joint.
        (MIXAMO, {"pelvis": "mixamorig:Hips", "spine": "mixamorig:Spine1",
                  "l_shoulder": "mixamorig:LeftArm", "r_elbow": "mixamorig:RightForeArm",
                  "l_hip": "mixamorig:LeftUpLeg", "r_knee": "mixamorig:RightLeg",
                  "l_ankle": "mixamorig:LeftFoot"}),
        (CMU_ASF, {"pelvis": "root", "neck": "lowerneck", "l_shoulder": "lhumerus",
                   "r_elbow": "rradius", "l_wrist": "lwrist", "l_hip": "lfemur",
                   "r_knee": "rtibia", "r_ankle": "rfoot"}),
        (SMPL, {"pelvis": "Pelvis", "l_shoulder": "L_Shoulder", "l_wrist": "L_Wrist",
                "r_hip": "R_Hip", "l_ankle": "L_Ankle"}),
        (UNREAL, {"pelvis": "pelvis", "neck": "neck_01", "l_shoulder": "upperarm_l",
                  "r_elbow": "lowerarm_r", "l_knee": "calf_l"}),
    ],
)  # fmt: skip
def test_map_key_joints_common_rigs(names, expected):
    mapping = map_key_joints(names)
    got = {k: names[mapping[k]] for k in expected}
    assert got == expected


def test_map_key_joints_missing_arms_names_them():
    names = ["Hips", "Spine", "Neck", "Head", "LeftUpLeg", "LeftLeg", "LeftFoot",
             "RightUpLeg", "RightLeg", "RightFoot"]  # fmt: skip
    with pytest.raises(RigMappingError) as info:
        map_key_joints(names)
    arms = ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist")
    assert info.value.missing == arms
    message = str(info.value)
    assert all(k in message for k in arms) and "--joint-map" in message
    assert "l_hip" not in message.split("(")[0]


def test_map_key_joints_end_sites_are_not_key_joints():
    names = ["Hips", "Spine", "Neck", "Neck_End"] + MIXAMO[6:]
    with pytest.raises(RigMappingError) as info:
        map_key_joints([n for n in names if not n.endswith("Head")] + ["Head_End"])
    assert info.value.missing == ("head",)


def test_map_key_joints_overrides_win():
    names = ["Hips", "Spine", "Neck", "Head", "Jnt07", "RightArm", "LeftForeArm", "RightForeArm",
             "LeftHand", "RightHand", "LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg",
             "LeftFoot", "RightFoot"]  # fmt: skip
    with pytest.raises(RigMappingError) as info:
        map_key_joints(names)
    assert info.value.missing == ("l_shoulder",)
    mapping = map_key_joints(names, {"l_shoulder": "Jnt07", "head": "neck"})
    assert mapping["l_shoulder"] == 4
    assert mapping["head"] == 2  # case-insensitive fallback, and it beats the alias table


def test_map_key_joints_unknown_override_raises():
    with pytest.raises(RigMappingError, match="'Nope'") as info:
        map_key_joints(MIXAMO, {"l_wrist": "Nope"})
    assert info.value.missing == ("l_wrist",)
    with pytest.raises(RigMappingError, match="left_pinky"):
        map_key_joints(MIXAMO, {"left_pinky": "mixamorig:LeftHand"})


def test_bone_path_through_common_ancestor():
    #        0
    #      1   3
    #      2   4
    parents = [-1, 0, 1, 0, 3]
    assert bone_path(parents, 2, 4) == [2, 1, 3, 4]
    assert bone_path(parents, 0, 4) == [3, 4]
    assert bone_path(parents, 4, 4) == []
