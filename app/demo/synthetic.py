"""Synthetic BVH clips of a simple humanoid, for demos and for tests without the real data.

The rig has the Bandai joint names (``Hips``, ``Spine``, ``Chest``, ``Neck``, ``Head``,
``Shoulder_L``, ``UpperArm_L``, ``LowerArm_L``, ``Hand_L``, ``UpperLeg_L``, ``LowerLeg_L``,
``Foot_L``, ``Toes_L`` and the ``_R`` side): 21 joints plus 5 End Sites, Y up, centimetres, facing
+Z at zero rotation with the character's left on +X, arms hanging at the sides. The root has six
channels ``Xposition Yposition Zposition Zrotation Xrotation Yrotation``, every other joint the
three rotations ``Zrotation Xrotation Yrotation``; as in BVH, a joint's rotation is
``Rz @ Rx @ Ry`` (degrees) applied after its parent's.

Each action is a small kinematic program of joint angles over time; a clip draws its speed,
amplitude, body size, heading, start position, posture offsets, phase and a smooth jitter from
the generator it is given, so clips of one action differ but stay recognisable. The root height
is solved so that the lowest foot point touches the ground (y = 0), plus flight for jumps.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.motion.bvh import Joint, Motion, write_bvh

log = logging.getLogger(__name__)

ACTIONS: frozenset[str] = frozenset(
    {
        "walk",
        "walk-back",
        "run",
        "wave",
        "bow",
        "squat",
        "jump",
        "kick",
        "punch",
        "turn-left",
        "turn-right",
    }
)
STYLES: frozenset[str] = frozenset({"normal", "energetic", "tired", "proud"})

DEMO_SENTENCES: dict[str, tuple[str, ...]] = {
    "walk": (
        "a person walks forward",
        "someone is walking slowly",
        "a man walks straight ahead",
        "the person takes a few steps forward",
        "she is walking at a normal pace",
    ),
    "walk-back": (
        "a person walks backwards",
        "someone steps back carefully",
        "the man is walking backward",
        "she takes a few steps back",
    ),
    "run": (
        "a person runs forward",
        "someone is running fast",
        "the man jogs ahead",
        "she runs quickly in a straight line",
        "a person is sprinting",
    ),
    "wave": (
        "he waves his right hand",
        "a person waves hello",
        "someone raises a hand and waves",
        "the person says goodbye with the right hand",
        "she is waving at someone",
    ),
    "bow": (
        "a person bows",
        "someone bows politely",
        "the man bends forward to bow",
        "she makes a deep bow and stands up again",
    ),
    "squat": (
        "a person squats down",
        "someone bends the knees and squats",
        "the man crouches down and stands back up",
        "she does a squat",
    ),
    "jump": (
        "a person jumps",
        "someone jumps up in place",
        "the man jumps with both feet",
        "she leaps into the air and lands",
    ),
    "kick": (
        "a person kicks with the right leg",
        "someone kicks forward",
        "the man kicks his right foot",
        "she does a front kick",
    ),
    "punch": (
        "a person punches forward",
        "someone throws a punch with the right hand",
        "the man punches with his right fist",
        "she is boxing",
    ),
    "turn-left": (
        "a person turns left",
        "someone turns around to the left",
        "the man turns to his left",
        "she turns left in place",
    ),
    "turn-right": (
        "a person turns right",
        "someone turns around to the right",
        "the man turns to his right",
        "she turns right in place",
    ),
}

# Typical clip length per action, seconds (varied by +-15 % per clip unless given).
_DURATION_S: dict[str, float] = {
    "walk": 4.0,
    "walk-back": 4.0,
    "run": 3.0,
    "wave": 3.5,
    "bow": 3.0,
    "squat": 3.5,
    "jump": 2.5,
    "kick": 2.5,
    "punch": 2.5,
    "turn-left": 3.0,
    "turn-right": 3.0,
}

# (name, parent name, offset in cm at body scale 1); End Sites are added after the chain ends.
_RIG: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("Hips", None, (0.0, 0.0, 0.0)),
    ("Spine", "Hips", (0.0, 10.0, 0.0)),
    ("Chest", "Spine", (0.0, 15.0, 0.0)),
    ("Neck", "Chest", (0.0, 22.0, 0.0)),
    ("Head", "Neck", (0.0, 10.0, 0.0)),
    ("Shoulder_L", "Chest", (4.0, 18.0, 0.0)),
    ("UpperArm_L", "Shoulder_L", (13.0, 0.0, 0.0)),
    ("LowerArm_L", "UpperArm_L", (0.0, -28.0, 0.0)),
    ("Hand_L", "LowerArm_L", (0.0, -25.0, 0.0)),
    ("Shoulder_R", "Chest", (-4.0, 18.0, 0.0)),
    ("UpperArm_R", "Shoulder_R", (-13.0, 0.0, 0.0)),
    ("LowerArm_R", "UpperArm_R", (0.0, -28.0, 0.0)),
    ("Hand_R", "LowerArm_R", (0.0, -25.0, 0.0)),
    ("UpperLeg_L", "Hips", (9.0, -5.0, 0.0)),
    ("LowerLeg_L", "UpperLeg_L", (0.0, -42.0, 0.0)),
    ("Foot_L", "LowerLeg_L", (0.0, -41.0, 0.0)),
    ("Toes_L", "Foot_L", (0.0, -6.0, 13.0)),
    ("UpperLeg_R", "Hips", (-9.0, -5.0, 0.0)),
    ("LowerLeg_R", "UpperLeg_R", (0.0, -42.0, 0.0)),
    ("Foot_R", "LowerLeg_R", (0.0, -41.0, 0.0)),
    ("Toes_R", "Foot_R", (0.0, -6.0, 13.0)),
)
_END_SITES: dict[str, tuple[float, float, float]] = {
    "Head": (0.0, 18.0, 0.0),
    "Hand_L": (0.0, -18.0, 0.0),
    "Hand_R": (0.0, -18.0, 0.0),
    "Toes_L": (0.0, 0.0, 6.0),
    "Toes_R": (0.0, 0.0, 6.0),
}
JOINT_NAMES: tuple[str, ...] = tuple(name for name, _, _ in _RIG)
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
ROTATION_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
_FOOT_SOLE_CM = 6.0  # the ankle (Foot_*) sits this high above the ground when standing


def _rig_order() -> list[tuple[str, str | None, tuple[float, float, float], bool]]:
    """Depth-first file order with End Sites: (name, parent, offset, is_end_site)."""
    children: dict[str | None, list[str]] = {}
    spec = {name: (parent, offset) for name, parent, offset in _RIG}
    for name, parent, _ in _RIG:
        children.setdefault(parent, []).append(name)
    order: list[tuple[str, str | None, tuple[float, float, float], bool]] = []

    def visit(name: str) -> None:
        parent, offset = spec[name]
        order.append((name, parent, offset, False))
        for child in children.get(name, []):
            visit(child)
        if name in _END_SITES:
            order.append((f"{name}_End", name, _END_SITES[name], True))

    visit("Hips")
    return order


_ORDER = _rig_order()
_INDEX = {name: i for i, (name, _, _, _) in enumerate(_ORDER)}
_PARENTS = np.array([-1 if p is None else _INDEX[p] for _, p, _, _ in _ORDER])
_BASE_OFFSETS = np.array([offset for _, _, offset, _ in _ORDER], dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Rotations


def _rot(axis: str, degrees: np.ndarray) -> np.ndarray:
    """Rotation matrices about one axis, shape (n, 3, 3) for angles of shape (n,)."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    rows = {
        "X": ((one, zero, zero), (zero, c, -s), (zero, s, c)),
        "Y": ((c, zero, s), (zero, one, zero), (-s, zero, c)),
        "Z": ((c, -s, zero), (s, c, zero), (zero, zero, one)),
    }[axis]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def euler_zxy_to_matrix(angles: np.ndarray) -> np.ndarray:
    """``Rz @ Rx @ Ry`` for BVH channels ``Zrotation Xrotation Yrotation``.

    Parameters
    ----------
    angles : ndarray, shape (n, 3)
        Degrees, columns (Z, X, Y).

    Returns
    -------
    ndarray, shape (n, 3, 3)
    """
    matrices: np.ndarray = (
        _rot("Z", angles[:, 0]) @ _rot("X", angles[:, 1]) @ _rot("Y", angles[:, 2])
    )
    return matrices


def matrix_to_euler_zxy(matrices: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_zxy_to_matrix`, X angle in [-90, 90].

    Parameters
    ----------
    matrices : ndarray, shape (n, 3, 3)

    Returns
    -------
    ndarray, shape (n, 3)
        Degrees, columns (Z, X, Y).
    """
    # R = Rz Rx Ry has R[2,1] = sin x, R[0,1] = -sin z cos x, R[1,1] = cos z cos x,
    # R[2,0] = -cos x sin y, R[2,2] = cos x cos y.
    x = np.arcsin(np.clip(matrices[:, 2, 1], -1.0, 1.0))
    z = np.arctan2(-matrices[:, 0, 1], matrices[:, 1, 1])
    y = np.arctan2(-matrices[:, 2, 0], matrices[:, 2, 2])
    degrees: np.ndarray = np.rad2deg(np.stack([z, x, y], axis=1))
    return degrees


def _world_positions(offsets: np.ndarray, local: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Forward kinematics of the synthetic rig.

    Parameters
    ----------
    offsets : ndarray, shape (n_joints, 3)
    local : ndarray, shape (n_frames, n_joints, 3, 3)
        Local rotations (identity for End Sites).
    root : ndarray, shape (n_frames, 3)

    Returns
    -------
    ndarray, shape (n_frames, n_joints, 3)
    """
    n_frames, n_joints = local.shape[:2]
    world_rot = np.empty_like(local)
    world_pos = np.empty((n_frames, n_joints, 3))
    for j in range(n_joints):
        p = _PARENTS[j]
        if p < 0:
            world_rot[:, j] = local[:, j]
            world_pos[:, j] = root + offsets[j]
        else:
            world_rot[:, j] = world_rot[:, p] @ local[:, j]
            world_pos[:, j] = world_pos[:, p] + world_rot[:, p] @ offsets[j]
    return world_pos


# ---------------------------------------------------------------------------------------------
# Clip parameters and helpers


@dataclass(frozen=True)
class _Clip:
    """Per-clip random variation; ``t`` is time in seconds, shape (n_frames,)."""

    t: np.ndarray
    speed: float  # cycle-rate multiplier
    amplitude: float  # joint-angle multiplier
    scale: float  # body size multiplier
    phase: float  # radians
    heading: float  # degrees about +Y, 0 = facing +Z
    slouch: float  # degrees of extra spine flexion (posture)
    head_pitch: float
    arm_spread: float  # degrees the arms hang away from the body

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size > 1 else 0.0


class _Pose:
    """Joint angles in degrees, columns (Z, X, Y) per joint, plus the root's path."""

    def __init__(self, n_frames: int) -> None:
        self.angles = {name: np.zeros((n_frames, 3)) for name in JOINT_NAMES}
        self.root_yaw = np.zeros(n_frames)  # about +Y, in the world
        self.root_pitch = np.zeros(n_frames)  # forward lean about the body's lateral axis
        self.root_roll = np.zeros(n_frames)  # sideways lean about the body's forward axis
        self.travel = np.zeros(n_frames)  # cm along the initial heading (negative = backwards)
        self.lift = np.zeros(n_frames)  # cm above ground contact (flight)

    def add(self, name: str, axis: str, values: np.ndarray | float) -> None:
        self.angles[name][:, "ZXY".index(axis)] += values

    # Anatomical helpers in the rig's frame (facing +Z, left = +X, see the module docstring).
    def flex_hip(self, side: str, degrees: np.ndarray | float) -> None:
        self.add(f"UpperLeg_{side}", "X", -np.asarray(degrees))  # thigh forward

    def flex_knee(self, side: str, degrees: np.ndarray | float) -> None:
        self.add(f"LowerLeg_{side}", "X", np.asarray(degrees))  # shank backward

    def flex_ankle(self, side: str, degrees: np.ndarray | float) -> None:
        self.add(f"Foot_{side}", "X", -np.asarray(degrees))  # toes up

    def flex_shoulder(self, side: str, degrees: np.ndarray | float) -> None:
        self.add(f"UpperArm_{side}", "X", -np.asarray(degrees))  # arm forward and up

    def abduct_shoulder(self, side: str, degrees: np.ndarray | float) -> None:
        sign = 1.0 if side == "L" else -1.0  # arm sideways and up
        self.add(f"UpperArm_{side}", "Z", sign * np.asarray(degrees))

    def flex_elbow(self, side: str, degrees: np.ndarray | float) -> None:
        self.add(f"LowerArm_{side}", "X", -np.asarray(degrees))  # forearm forward


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    smooth: np.ndarray = x * x * (3.0 - 2.0 * x)
    return smooth


def _bump(t: np.ndarray, start: float, rise: float, hold: float, fall: float) -> np.ndarray:
    """0 -> 1 over ``rise`` s from ``start``, 1 for ``hold`` s, back to 0 over ``fall`` s."""
    up = _smoothstep((t - start) / max(rise, 1e-6))
    down = _smoothstep((t - start - rise - hold) / max(fall, 1e-6))
    bump: np.ndarray = up * (1.0 - down)
    return bump


def _smooth_noise(rng: np.random.Generator, t: np.ndarray, degrees: float) -> np.ndarray:
    """A few random slow sinusoids: jitter of about ``degrees`` amplitude, shape (n_frames,)."""
    freqs = rng.uniform(0.2, 1.5, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    weights = rng.normal(0, degrees / np.sqrt(3), 3)
    waves = weights[:, None] * np.sin(2 * np.pi * freqs[:, None] * t + phases[:, None])
    noise: np.ndarray = waves.sum(axis=0)
    return noise


def _gait(
    pose: _Pose,
    c: _Clip,
    *,
    freq: float,
    hip: float,
    knee: float,
    arm: float,
    elbow: float,
    stance_knee: float = 5.0,
    backward: bool = False,
) -> np.ndarray:
    """Alternating leg and arm swing; returns the gait phase (radians), shape (n_frames,).

    ``backward`` reverses the swing: the knee bends while the thigh moves back, not forward.
    """
    w: np.ndarray = 2 * np.pi * freq * c.speed * c.t + c.phase
    a = c.amplitude
    for side, shift in (("L", 0.0), ("R", np.pi)):
        s = np.sin(w + shift)
        pose.flex_hip(side, hip * a * s + 0.2 * hip)
        # The knee bends most while the leg swings forward (hip flexion rising).
        swing = np.clip(np.cos(w + shift) * (-1.0 if backward else 1.0), 0.0, None)
        pose.flex_knee(side, stance_knee + knee * a * swing**2)
        pose.flex_ankle(side, 8.0 * a * np.sin(w + shift - 0.8))
        pose.flex_shoulder(side, -arm * a * s)  # arms swing opposite to their leg
        pose.flex_elbow(side, elbow + 0.3 * elbow * a * (1 - s))
    pose.add("Spine", "Y", 5.0 * a * np.sin(w))  # counter-rotation of the trunk
    pose.root_yaw += -4.0 * a * np.sin(w)  # pelvis yaws with the stride
    return w


# ---------------------------------------------------------------------------------------------
# Actions: each fills a _Pose


def _walk(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    freq = 0.9
    _gait(pose, c, freq=freq, hip=24.0, knee=45.0, arm=16.0, elbow=12.0)
    stride = 135.0 * c.scale * (0.85 + 0.15 * c.amplitude)  # cm per gait cycle
    pose.travel += stride * freq * c.speed * c.t
    pose.root_pitch += 3.0


def _walk_back(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    freq = 0.75
    _gait(pose, c, freq=freq, hip=16.0, knee=35.0, arm=8.0, elbow=25.0, backward=True)
    pose.travel -= 70.0 * c.scale * freq * c.speed * c.t
    pose.root_pitch += 6.0  # leaning forward and looking down while stepping back
    pose.add("Spine", "X", 6.0)
    pose.add("Neck", "X", 12.0)
    for side in "LR":
        pose.flex_ankle(side, -10.0)  # reaching back with the toes


def _run(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    freq = 1.45
    w = _gait(pose, c, freq=freq, hip=38.0, knee=85.0, arm=32.0, elbow=85.0, stance_knee=25.0)
    pose.travel += 230.0 * c.scale * freq * c.speed * c.t
    pose.root_pitch += 12.0 * c.amplitude
    pose.lift += 5.0 * c.scale * np.abs(np.sin(w))  # brief flight twice per cycle


def _wave(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    raised = _bump(c.t, 0.2, 0.5, max(c.duration - 1.2, 0.1), 0.5)
    # Upper arm out to the side and twisted about its long axis, so that the elbow bends the
    # forearm upwards in the frontal plane; waving is the elbow swinging the forearm about that.
    pose.abduct_shoulder("R", (95.0 + 10.0 * c.amplitude) * raised)
    pose.add("UpperArm_R", "Y", -90.0 * raised)
    wave = np.sin(2 * np.pi * 2.4 * c.speed * c.t + c.phase)
    pose.flex_elbow("R", (75.0 + 25.0 * c.amplitude * wave) * raised)
    pose.add("Hand_R", "Z", 12.0 * c.amplitude * raised * wave)
    pose.add("Head", "Y", -10.0 * raised)  # looks towards the waving hand
    pose.root_roll += 2.0 * raised
    _stand(pose, c, rng)


def _bow(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    hold = max(0.2, 0.6 / c.speed)
    down = 0.9 / c.speed
    depth = _bump(c.t, 0.3, down, hold, down)
    bend = 45.0 * c.amplitude * depth
    pose.root_pitch += 0.35 * bend  # the pelvis tips forward ...
    for side in "LR":
        pose.flex_hip(side, 0.35 * bend)  # ... while the legs stay upright
        pose.flex_shoulder(side, 0.3 * bend)  # arms hang vertically
    pose.add("Spine", "X", 0.35 * bend)
    pose.add("Chest", "X", 0.3 * bend)
    pose.add("Neck", "X", 0.15 * bend)
    _stand(pose, c, rng)


def _squat(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    n_reps = 1 if c.duration < 3.2 else 2
    period = c.duration / n_reps
    depth = sum(
        _bump(c.t, k * period + 0.2, 0.4 * period - 0.2, 0.1 * period, 0.4 * period)
        for k in range(n_reps)
    )
    a = min(c.amplitude, 1.15) * depth
    for side in "LR":
        pose.flex_hip(side, 95.0 * a)
        pose.flex_knee(side, 115.0 * a)
        pose.flex_ankle(side, 25.0 * a)
        pose.flex_shoulder(side, 70.0 * a)  # arms forward for balance
    pose.root_pitch += 35.0 * a
    pose.add("Neck", "X", -20.0 * a)


def _jump(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    t0 = 0.3 * c.duration
    crouch = _bump(c.t, t0 - 0.35, 0.3, 0.05, 0.15) + _bump(c.t, t0 + 0.55, 0.1, 0.05, 0.4)
    flight = np.clip((c.t - t0 - 0.05) / 0.45, 0.0, 1.0)
    height = 28.0 * c.scale * c.amplitude
    pose.lift += height * 4.0 * flight * (1.0 - flight)
    swing = _bump(c.t, t0 - 0.2, 0.25, 0.2, 0.4)
    for side in "LR":
        pose.flex_hip(side, 60.0 * crouch + 10.0 * swing)
        pose.flex_knee(side, 80.0 * crouch + 15.0 * swing)
        pose.flex_ankle(side, 20.0 * crouch - 25.0 * swing)
        pose.flex_shoulder(side, -30.0 * crouch + 150.0 * swing)
        pose.flex_elbow(side, 20.0)
    pose.root_pitch += 25.0 * crouch


def _kick(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    t0 = rng.uniform(0.3, 0.5) * c.duration
    chamber = _bump(c.t, t0 - 0.25, 0.25, 0.25, 0.35)
    extend = _bump(c.t, t0, 0.15, 0.1, 0.25)
    pose.flex_hip("R", 80.0 * c.amplitude * chamber)
    pose.flex_knee("R", 90.0 * chamber * (1.0 - 0.9 * extend))
    pose.flex_ankle("R", -30.0 * extend)
    pose.root_pitch -= 10.0 * chamber  # leaning back
    for side in "LR":
        pose.abduct_shoulder(side, 35.0 * chamber)
        pose.flex_elbow(side, 40.0 * chamber)
    pose.flex_knee("L", 12.0 * chamber)


def _punch(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    n_punches = int(rng.integers(2, 4))
    times = np.linspace(0.2, 0.8, n_punches) * c.duration
    hit = sum(_bump(c.t, tp, 0.12 / c.speed, 0.08, 0.25 / c.speed) for tp in times)
    guard = _bump(c.t, 0.0, 0.3, c.duration - 0.8, 0.4)
    pose.flex_shoulder("R", 50.0 * guard + 40.0 * c.amplitude * hit)
    pose.flex_elbow("R", 120.0 * guard * (1.0 - 0.95 * hit))
    pose.flex_shoulder("L", 55.0 * guard)
    pose.flex_elbow("L", 125.0 * guard)
    pose.add("Spine", "Y", 20.0 * c.amplitude * hit)  # the trunk turns into the punch
    for side, sign in (("L", -1.0), ("R", 1.0)):
        pose.flex_hip(side, 15.0 * guard)
        pose.flex_knee(side, 20.0 * guard)
        pose.add(f"UpperLeg_{side}", "Y", sign * 8.0 * guard)


def _turn(pose: _Pose, c: _Clip, rng: np.random.Generator, direction: float) -> None:
    angle = rng.uniform(90.0, 180.0) * direction
    turning = _smoothstep((c.t - 0.3) / max(c.duration - 0.8, 0.5))
    pose.root_yaw += angle * turning
    steps = np.sin(np.pi * turning) ** 2  # stepping only while turning
    w = 2 * np.pi * 1.6 * c.speed * c.t + c.phase
    for side, shift in (("L", 0.0), ("R", np.pi)):
        s = np.clip(np.sin(w + shift), 0.0, None)
        pose.flex_hip(side, 22.0 * c.amplitude * steps * s)
        pose.flex_knee(side, 40.0 * c.amplitude * steps * s)
    pose.add("Head", "Y", 15.0 * direction * steps)  # look into the turn
    _stand(pose, c, rng)


def _stand(pose: _Pose, c: _Clip, rng: np.random.Generator) -> None:
    """Standing sway added under the upper-body actions."""
    pose.root_roll += _smooth_noise(rng, c.t, 1.5)
    pose.add("Spine", "Z", _smooth_noise(rng, c.t, 1.5))


_ACTION_FNS: dict[str, Callable[[_Pose, _Clip, np.random.Generator], None]] = {
    "walk": _walk,
    "walk-back": _walk_back,
    "run": _run,
    "wave": _wave,
    "bow": _bow,
    "squat": _squat,
    "jump": _jump,
    "kick": _kick,
    "punch": _punch,
    "turn-left": lambda p, c, r: _turn(p, c, r, +1.0),
    "turn-right": lambda p, c, r: _turn(p, c, r, -1.0),
}

# style -> (speed factor, amplitude factor, slouch degrees, head pitch degrees)
_STYLE_EFFECT: dict[str, tuple[float, float, float, float]] = {
    "normal": (1.0, 1.0, 0.0, 0.0),
    "energetic": (1.2, 1.25, -2.0, -3.0),
    "tired": (0.8, 0.75, 10.0, 12.0),
    "proud": (0.95, 1.05, -8.0, -10.0),
}


# ---------------------------------------------------------------------------------------------
# Public API


def make_motion(
    action: str,
    *,
    rng: np.random.Generator,
    fps: float = 30.0,
    duration_s: float | None = None,
    style: str = "normal",
) -> Motion:
    """A synthetic clip of ``action`` as a :class:`~app.motion.bvh.Motion`.

    Parameters
    ----------
    action : str
        One of :data:`ACTIONS`.
    rng : numpy.random.Generator
        Source of the per-clip variation (speed, amplitude, body size, heading, posture, jitter).
    fps : float
        Frames per second.
    duration_s : float, optional
        Clip length; default the action's typical length, varied by +-15 %.
    style : str
        One of :data:`STYLES`: scales speed and amplitude and shifts the posture.

    Returns
    -------
    Motion
        21 joints + 5 End Sites, ``frames`` of shape (n_frames, 66).
    """
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; expected one of {sorted(ACTIONS)}")
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; expected one of {sorted(STYLES)}")
    if not (np.isfinite(fps) and 1.0 <= fps <= 1000.0):
        raise ValueError(f"fps must be in [1, 1000], got {fps}")
    if duration_s is None:
        duration_s = _DURATION_S[action] * rng.uniform(0.85, 1.15)
    if not (np.isfinite(duration_s) and 0.0 < duration_s <= 600.0):
        raise ValueError(f"duration_s must be in (0, 600] seconds, got {duration_s}")

    speed_f, amp_f, slouch_f, head_f = _STYLE_EFFECT[style]
    n_frames = max(2, round(duration_s * fps))
    clip = _Clip(
        t=np.arange(n_frames) / fps,
        speed=speed_f * rng.uniform(0.85, 1.2),
        amplitude=amp_f * rng.uniform(0.85, 1.15),
        scale=rng.uniform(0.88, 1.12),
        phase=rng.uniform(0.0, 2 * np.pi),
        heading=rng.uniform(-180.0, 180.0),
        slouch=slouch_f + rng.normal(0.0, 3.0),
        head_pitch=head_f + rng.normal(0.0, 4.0),
        arm_spread=rng.uniform(3.0, 9.0),
    )
    pose = _Pose(n_frames)
    _ACTION_FNS[action](pose, clip, rng)

    # Posture common to every clip, plus smooth jitter on every joint.
    pose.add("Spine", "X", 0.6 * clip.slouch)
    pose.add("Chest", "X", 0.4 * clip.slouch)
    pose.add("Neck", "X", clip.head_pitch)
    for side in "LR":
        pose.abduct_shoulder(side, clip.arm_spread)
    for name in JOINT_NAMES[1:]:  # the root's own jitter is the standing sway
        for axis in "ZXY":
            pose.add(name, axis, _smooth_noise(rng, clip.t, 1.0))

    # Root orientation: heading and yaw about the world's Y, then lean in the body's frame,
    # i.e. R = Ry(yaw) Rx(pitch) Rz(roll), written as the BVH root's Z X Y channels.
    yaw = clip.heading + pose.root_yaw
    root_matrix = _rot("Y", yaw) @ _rot("X", pose.root_pitch) @ _rot("Z", pose.root_roll)
    root_euler = matrix_to_euler_zxy(root_matrix)

    offsets = _BASE_OFFSETS * clip.scale
    local = np.empty((n_frames, len(_ORDER), 3, 3))
    local[:] = np.eye(3)
    local[:, 0] = root_matrix
    for name in JOINT_NAMES[1:]:
        local[:, _INDEX[name]] = euler_zxy_to_matrix(pose.angles[name])
    heading_dir = np.array(
        [np.sin(np.deg2rad(clip.heading)), 0.0, np.cos(np.deg2rad(clip.heading))]
    )
    start = np.array([rng.normal(0.0, 50.0), 0.0, rng.normal(0.0, 50.0)])
    path = start + pose.travel[:, None] * heading_dir

    # Ground contact: lift the root so the lowest foot point (sole under the ankle, toes, toe
    # tip) is at y = 0, then add the flight height.
    world = _world_positions(offsets, local, np.zeros((n_frames, 3)))
    sole = world[:, [_INDEX["Foot_L"], _INDEX["Foot_R"]], 1] - _FOOT_SOLE_CM * clip.scale
    toes = world[:, [_INDEX[n] for n in ("Toes_L", "Toes_R", "Toes_L_End", "Toes_R_End")], 1]
    lowest = np.minimum(sole.min(axis=1), toes.min(axis=1))
    root_position = path + np.stack(
        [np.zeros(n_frames), -lowest + pose.lift, np.zeros(n_frames)], axis=1
    )

    columns = [root_position, root_euler]
    columns += [pose.angles[name] for name in JOINT_NAMES[1:]]
    frames = np.concatenate(columns, axis=1)
    joints = []
    for (name, parent, _, is_end), offset in zip(_ORDER, offsets, strict=True):
        channels = () if is_end else ROOT_CHANNELS if parent is None else ROTATION_CHANNELS
        joints.append(
            Joint(name, -1 if parent is None else _INDEX[parent], offset, channels, is_end)
        )
    channel_offsets = tuple(np.cumsum([0] + [len(j.channels) for j in joints[:-1]]).tolist())
    log.debug("synthetic %s (%s): %d frames at %g fps", action, style, n_frames, fps)
    return Motion(tuple(joints), 1.0 / fps, frames, channel_offsets)


def make_clip(
    action: str,
    *,
    rng: np.random.Generator,
    fps: float = 30.0,
    duration_s: float | None = None,
    style: str = "normal",
) -> str:
    """BVH text of a synthetic clip; see :func:`make_motion` for the parameters."""
    motion = make_motion(action, rng=rng, fps=fps, duration_s=duration_s, style=style)
    return write_bvh(motion, precision=7)
