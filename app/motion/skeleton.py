"""Forward kinematics of a BVH skeleton and the mapping of rig joints to 16 key joints.

Forward kinematics follows the BVH convention: each joint's local transform is a translation
(its OFFSET, or its position channels) followed by its rotation channels composed in the order
they are listed (intrinsic), ``R_local = R_c1 @ R_c2 @ R_c3``; world transforms chain from the
root, ``R_world = R_parent_world @ R_local`` and ``p_world = p_parent_world + R_parent_world @ t``.

Key-joint mapping matches rig joint names against an alias table that covers the Bandai rig,
Reallusion iClone/Character Creator (``CC_Base_*``), Mixamo, the CMU BVH conversions, the CMU ASF
names, SMPL, 3ds Max Biped and Unreal-style ``*_l`` names. Matching ignores case, separators,
namespaces (``mixamorig:``) and known rig prefixes, and understands ``L_``/``_L``/``Left``/``l``
side markers; user overrides win over the table.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from app.motion._rotations import euler_to_matrix

if TYPE_CHECKING:
    from app.motion.bvh import Motion

log = logging.getLogger(__name__)

KEY_JOINTS: tuple[str, ...] = (
    "pelvis",
    "spine",
    "neck",
    "head",
    "l_shoulder",
    "r_shoulder",
    "l_elbow",
    "r_elbow",
    "l_wrist",
    "r_wrist",
    "l_hip",
    "r_hip",
    "l_knee",
    "r_knee",
    "l_ankle",
    "r_ankle",
)

POSITION_MODES = frozenset({"auto", "absolute", "relative"})

_ROTATION_CHANNELS = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POSITION_CHANNELS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}

# Aliases in priority order. Entries containing an upper-case letter or ':' are exact rig names
# (compared case-insensitively with the whole joint name, side written out); the others are
# normalised base names (lower-case, no separators, leading zeros of numbers dropped) compared
# with the joint name after its side marker and rig prefix are removed.
_CENTRAL_ALIASES: dict[str, tuple[str, ...]] = {
    # CC_Base_Hip is the translating root and CC_Base_Pelvis its child at the same place; the
    # legs hang from the pelvis, so it is preferred. "root" last: the ASF root is the pelvis.
    "pelvis": ("pelvis", "hips", "hip", "rootpelvis", "root"),
    # A mid-trunk joint, about half way from pelvis to neck on each rig: Bandai Chest (0.6),
    # CC_Base_Spine02 (0.5), Mixamo Spine1 (0.4), SMPL Spine2.
    "spine": (
        "CC_Base_Spine02",
        "mixamorig:Spine1",
        "chest",
        "spine2",
        "spine1",
        "spine",
        "waist",
        "upperback",
        "lowerback",
        "torso",
        "spine3",
        "thorax",
        "abdomen",
    ),
    "neck": ("neck", "necktwist1", "neck1", "lowerneck", "neck2", "upperneck"),
    "head": ("head", "head1", "headtop"),
}
# Side joints: "shoulder" is the glenohumeral joint, so the upper-arm names come before
# "shoulder", which on Mixamo/CMU/Bandai rigs is the clavicle (on SMPL it is the real joint).
_SIDE_ALIASES: dict[str, tuple[str, ...]] = {
    "shoulder": ("upperarm", "arm", "humerus", "uparm", "shoulder"),
    "elbow": ("forearm", "lowerarm", "elbow", "radius", "lowarm"),
    "wrist": ("wrist", "hand"),
    "hip": ("upleg", "thigh", "upperleg", "femur", "hip", "upleg1"),
    "knee": ("leg", "calf", "lowerleg", "knee", "shin", "tibia", "loleg", "lowleg"),
    "ankle": ("ankle", "foot"),
}
_SIDE_WORDS = {"l": "l", "left": "l", "r": "r", "right": "r"}
_RIG_PREFIX = re.compile(
    r"^(cc_base_|bip0*1[\s_]*|bip001[\s_]*|character\d*_|def[-_]|mixamorig\d*_|b_|bone_)",
    re.IGNORECASE,
)
_END_SITE = re.compile(r"_End\d*$")
_TOKEN = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


class RigMappingError(ValueError):
    """The rig's joints cannot be matched to the key joints.

    Attributes
    ----------
    missing : tuple of str
        Key joints that could not be mapped (or whose override named no joint).
    """

    def __init__(self, message: str, missing: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.missing: tuple[str, ...] = tuple(missing)


def _norm_base(text: str) -> str:
    """Lower-case alphanumerics only, leading zeros of numbers removed ('Spine01' -> 'spine1')."""
    compact = re.sub(r"[^0-9a-z]", "", text.lower())
    return re.sub(r"0+(\d)", r"\1", compact)


def _name_readings(name: str) -> set[tuple[str | None, str]]:
    """All plausible (side, base) readings of a joint name; side is 'l', 'r' or None."""
    bare = name.rsplit(":", 1)[-1]
    bare = _RIG_PREFIX.sub("", bare)
    readings: set[tuple[str | None, str]] = {(None, _norm_base(bare))}
    tokens = [t.lower() for t in _TOKEN.findall(bare)]
    if len(tokens) >= 2:
        if tokens[0] in _SIDE_WORDS:
            readings.add((_SIDE_WORDS[tokens[0]], _norm_base("".join(tokens[1:]))))
        if tokens[-1] in _SIDE_WORDS:
            readings.add((_SIDE_WORDS[tokens[-1]], _norm_base("".join(tokens[:-1]))))
    compact = _norm_base(bare)
    for word, side in (("left", "l"), ("right", "r")):
        if compact.startswith(word) and len(compact) > len(word):
            readings.add((side, compact[len(word) :]))
        if compact.endswith(word) and len(compact) > len(word):
            readings.add((side, compact[: -len(word)]))
    # ASF-style 'lhumerus', 'rfemur': a bare one-letter prefix. Only ever accepted when the rest
    # is exactly an alias, so 'leg' -> ('l', 'eg') is harmless.
    if len(compact) > 1 and compact[0] in "lr":
        readings.add((compact[0], compact[1:]))
    return readings


def _key_aliases(key: str) -> tuple[str | None, tuple[str, ...]]:
    if key in _CENTRAL_ALIASES:
        return None, _CENTRAL_ALIASES[key]
    side, part = key.split("_", 1)
    return side, _SIDE_ALIASES[part]


def _exact_rig_name(alias: str) -> str | None:
    """Exact-name aliases carry an upper-case letter or ':'; returns it lower-cased, else None."""
    if alias == alias.lower() and ":" not in alias:
        return None
    return alias.lower()


def map_key_joints(
    joint_names: Sequence[str], overrides: Mapping[str, str] | None = None
) -> dict[str, int]:
    """Map each of the 16 :data:`KEY_JOINTS` to a joint index of a rig.

    Parameters
    ----------
    joint_names : sequence of str, length n_joints
        The rig's joint names in file order (``Motion.joint_names``). Names ending in ``_End``
        (End Sites) are never matched automatically.
    overrides : mapping of str to str, optional
        Key joint -> rig joint name; these win over the alias table. Names are matched exactly,
        then case-insensitively.

    Returns
    -------
    dict of str to int
        Every key joint mapped to an index into ``joint_names``, in :data:`KEY_JOINTS` order.

    Raises
    ------
    RigMappingError
        If an override names an unknown key joint or rig joint, or some key joints cannot be
        found; the message lists them and how to supply them (``--joint-map``).
    """
    names = list(joint_names)
    overrides = dict(overrides or {})
    mapping: dict[str, int] = {}

    bad_keys = sorted(k for k in overrides if k not in KEY_JOINTS)
    if bad_keys:
        raise RigMappingError(
            f"unknown key joint(s) in joint map: {', '.join(bad_keys)} "
            f"(key joints are: {', '.join(KEY_JOINTS)})",
            missing=bad_keys,
        )
    lower_index: dict[str, int] = {}
    for i, n in enumerate(names):
        lower_index.setdefault(n.lower(), i)
    unknown: list[str] = []
    for key, joint in overrides.items():
        if joint in names:
            mapping[key] = names.index(joint)
        elif joint.lower() in lower_index:
            mapping[key] = lower_index[joint.lower()]
        else:
            unknown.append(f"{key}={joint!r}")
    if unknown:
        raise RigMappingError(
            f"joint map names joints that are not in the rig: {', '.join(unknown)}",
            missing=[u.split("=", 1)[0] for u in unknown],
        )

    # End Sites (named '<parent>_End', maybe with a number) are tips, never key joints.
    readings = [set() if _END_SITE.search(n) else _name_readings(n) for n in names]
    for key in KEY_JOINTS:
        if key in mapping:
            continue
        side, aliases = _key_aliases(key)
        found = _find_alias(names, readings, side, aliases)
        if found is not None:
            mapping[key] = found

    missing = [k for k in KEY_JOINTS if k not in mapping]
    if missing:
        shown = ", ".join(names[:40]) + (" ..." if len(names) > 40 else "")
        raise RigMappingError(
            f"cannot map key joint(s) {', '.join(missing)} to this rig's joints ({shown}); "
            "name them with --joint-map, e.g. --joint-map "
            + ",".join(f"{k}=<joint name>" for k in missing[:2]),
            missing=missing,
        )
    _warn_shared_joints(mapping, names)
    return {k: mapping[k] for k in KEY_JOINTS}


def _find_alias(
    names: Sequence[str],
    readings: Sequence[set[tuple[str | None, str]]],
    side: str | None,
    aliases: Sequence[str],
) -> int | None:
    for alias in aliases:
        exact = _exact_rig_name(alias)
        if exact is not None:
            for i, n in enumerate(names):
                if n.lower() == exact:
                    return i
            continue
        wanted = (side, alias)
        for i, r in enumerate(readings):
            if wanted in r:
                return i
    return None


def _warn_shared_joints(mapping: Mapping[str, int], names: Sequence[str]) -> None:
    seen: dict[int, str] = {}
    for key, idx in mapping.items():
        if idx in seen:
            log.warning("key joints %s and %s both map to rig joint %r", seen[idx], key, names[idx])
        seen.setdefault(idx, key)


def _joint_closure(motion: Motion, joints: Sequence[int]) -> NDArray[np.bool_]:
    """Mask of the requested joints and all their ancestors."""
    need = np.zeros(len(motion.joints), dtype=bool)
    for j in joints:
        while j >= 0 and not need[j]:
            need[j] = True
            j = motion.joints[j].parent
    return need


def _local_translation(motion: Motion, j: int, position_mode: str) -> NDArray[np.float64] | None:
    """Per-frame local translation (n_frames, 3) of joint j, or None when it is the OFFSET.

    ``absolute`` position channels replace the OFFSET (Bandai: Hips carries its world position,
    the other joints repeat their OFFSET); ``relative`` ones are added to it (iClone exports: the
    CC_Base_Hip root has OFFSET y=105 and channels near zero). ``auto`` decides per joint: a
    channel vector p is absolute when its median projection on the OFFSET direction exceeds half
    the OFFSET length, i.e. when p is closer to the OFFSET than to zero.
    """
    joint = motion.joints[j]
    cols = [
        (motion.channel_offsets[j] + c, _POSITION_CHANNELS[name])
        for c, name in enumerate(joint.channels)
        if name in _POSITION_CHANNELS
    ]
    if not cols:
        return None
    offset = np.asarray(joint.offset, dtype=np.float64)
    values = np.zeros((motion.n_frames, 3))
    axes_present = np.zeros(3, dtype=bool)
    for col, axis in cols:
        values[:, axis] = motion.frames[:, col]
        axes_present[axis] = True
    mode = position_mode
    if mode == "auto":
        length = float(np.linalg.norm(offset[axes_present]))
        if length < 1e-9:
            mode = "absolute"
        else:
            projection = values[:, axes_present] @ (offset[axes_present] / length)
            mode = "absolute" if float(np.median(projection)) > 0.5 * length else "relative"
    if mode == "absolute":
        translation = np.where(axes_present, values, offset)
    else:
        translation = offset + values
    return translation


def forward_kinematics(
    motion: Motion,
    *,
    joints: Sequence[int] | None = None,
    position_mode: str = "auto",
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World positions and rotations of every joint in every frame.

    Vectorised over frames; the loop runs over joints only.

    Parameters
    ----------
    motion : Motion
    joints : sequence of int, optional
        Compute only these joints (and, internally, their ancestors); the outputs then hold
        them in this order. Default: all joints, End Sites included, in file order.
    position_mode : {"auto", "absolute", "relative"}
        How position channels combine with the OFFSET (see :func:`_local_translation`).

    Returns
    -------
    positions : array, shape (n_frames, n_out_joints, 3)
        World positions in the file's units and axes.
    rotations : array, shape (n_frames, n_out_joints, 3, 3)
        World rotation matrices (End Sites take their parent's).
    """
    if position_mode not in POSITION_MODES:
        raise ValueError(
            f"position_mode must be one of {sorted(POSITION_MODES)} (got {position_mode!r})"
        )
    n_joints = len(motion.joints)
    wanted = list(range(n_joints)) if joints is None else [int(j) for j in joints]
    bad = [j for j in wanted if not 0 <= j < n_joints]
    if bad:
        raise ValueError(f"joint indices out of range 0..{n_joints - 1}: {bad}")
    need = _joint_closure(motion, wanted)
    n_frames = motion.n_frames
    frames = motion.frames
    world_pos: dict[int, NDArray[np.float64]] = {}
    world_rot: dict[int, NDArray[np.float64]] = {}
    identity = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
    scaled = [
        motion.joints[j].name
        for j in np.flatnonzero(need)
        if any(c.endswith("scale") for c in motion.joints[j].channels)
    ]
    if scaled:
        log.warning("scale channels ignored by forward kinematics (joints %s)", scaled)
    for j in map(int, np.flatnonzero(need)):
        joint = motion.joints[j]
        translation = _local_translation(motion, j, position_mode)
        rot_cols = [
            (motion.channel_offsets[j] + c, _ROTATION_CHANNELS[name])
            for c, name in enumerate(joint.channels)
            if name in _ROTATION_CHANNELS
        ]
        local_rot = (
            euler_to_matrix(frames[:, [c for c, _ in rot_cols]], "".join(a for _, a in rot_cols))
            if rot_cols
            else None
        )
        if joint.parent < 0:
            pos = (
                np.broadcast_to(np.asarray(joint.offset, dtype=np.float64), (n_frames, 3))
                if translation is None
                else translation
            )
            rot = identity if local_rot is None else local_rot
        else:
            parent_rot = world_rot[joint.parent]
            if translation is None:
                step = parent_rot @ np.asarray(joint.offset, dtype=np.float64)
            else:
                step = np.einsum("fij,fj->fi", parent_rot, translation)
            pos = world_pos[joint.parent] + step
            rot = parent_rot if local_rot is None else parent_rot @ local_rot
        world_pos[j] = pos
        world_rot[j] = rot
    positions = (
        np.stack([world_pos[j] for j in wanted], axis=1) if wanted else np.zeros((n_frames, 0, 3))
    )
    rotations = (
        np.stack([world_rot[j] for j in wanted], axis=1)
        if wanted
        else np.zeros((n_frames, 0, 3, 3))
    )
    return np.ascontiguousarray(positions), np.ascontiguousarray(rotations)


def detect_up_axis(head: NDArray[np.float64], feet: NDArray[np.float64]) -> NDArray[np.float64]:
    """The world up direction: the coordinate axis nearest the mean foot-to-head vector.

    The rest pose is no guide on every rig (Bandai bones lie along local X, so its zero pose is
    not upright), so the axis is read from the motion itself: people spend most of a clip with
    the head above the feet.

    Parameters
    ----------
    head : array, shape (n_frames, 3)
    feet : array, shape (n_frames, 3)
        E.g. the mid-point of the ankles.

    Returns
    -------
    array, shape (3,)
        A signed unit coordinate vector, e.g. ``[0, 1, 0]`` for Y-up or ``[0, 0, 1]`` for Z-up.
    """
    mean = np.mean(head - feet, axis=0)
    axis = int(np.argmax(np.abs(mean)))
    up = np.zeros(3)
    up[axis] = 1.0 if mean[axis] >= 0 else -1.0
    if np.abs(mean[axis]) < 1e-12:
        log.warning("cannot tell the up axis (head and feet coincide); assuming +Y")
        up[:] = (0.0, 1.0, 0.0)
    return up


def bone_path(parents: Sequence[int], a: int, b: int) -> list[int]:
    """Joints whose parent-bones form the hierarchy path between joints a and b.

    Returns the child joint of every bone on the path (each bone is (parent[j], j)), in order
    from a to b.
    """
    ancestors_a = []
    j = a
    while j >= 0:
        ancestors_a.append(j)
        j = parents[j]
    set_a = {x: i for i, x in enumerate(ancestors_a)}
    path_b = []
    j = b
    while j >= 0 and j not in set_a:
        path_b.append(j)
        j = parents[j]
    if j < 0:
        raise ValueError(f"joints {a} and {b} share no ancestor")
    return ancestors_a[: set_a[j]] + path_b[::-1]
