"""Frames of a shaded 3D figure for a motion clip: capsule limbs, a head sphere, a floor grid.

Pure: numpy and Pillow in, RGB arrays or the encoder's yuv420p planes out (encoding them as
video is :mod:`app.clips.media`'s job).

Scene
-----
- Joint positions by :func:`~app.motion.skeleton.forward_kinematics` for the 16 key joints
  (:func:`~app.motion.skeleton.map_key_joints`) plus a tip for each hand and foot (the end of
  the longest bone chain below the wrist or ankle), rotated to a Y-up frame by the up axis read
  from the motion (:func:`~app.motion.skeleton.detect_up_axis`); one video frame per BVH
  frame by default (resampled linearly only when a ``max_fps`` cap is set and exceeded).
- Sizes follow the body: limb radii, camera distance and grid spacing are fractions of the body
  scale (trunk plus mean leg length, from median bone lengths, as in the features).
- The camera keeps one direction for the whole clip (3/4 front view of the initial facing, at a
  fixed elevation), so the horizon and the shading light stay still, and its position follows
  the Gaussian-smoothed pelvis over the floor. The grid is fixed to the world, so travel shows
  as the floor scrolling past.
- Limbs are capsules (a quad between two end discs, radii tapering), drawn far to near
  (painter's algorithm on the camera depth of their midpoints). Lambert shading of a cylinder
  from a light fixed to the camera: for a limb with axis ``u`` seen from direction ``v``, the
  surface normal across the visible width is ``n(s) = s w + sqrt(1 - s^2) v_perp`` for
  ``s in [-1, 1]`` (``v_perp`` the view direction without its ``u`` part, ``w = u x v_perp``),
  and the intensity ``ambient + diffuse * max(0, n(s) . light)``. Each capsule is painted as
  nested, narrower capsules shifted towards the brightest ``s``, each in the intensity of the
  band it leaves visible, over a dark outline; the head sphere the same way in two dimensions.

Cost per frame is a few hundred Pillow polygon and ellipse calls on precomputed vertices; the
geometry of every frame is computed with numpy, in chunks of frames.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw

from app.motion.bvh import Motion
from app.motion.features import resample_linear, rotation_to_y_up, smooth_keeping_trends
from app.motion.skeleton import (
    KEY_JOINTS,
    bone_path,
    detect_up_axis,
    forward_kinematics,
    map_key_joints,
)

log = logging.getLogger(__name__)

_K = {name: i for i, name in enumerate(KEY_JOINTS)}
_HAND_L, _HAND_R, _FOOT_L, _FOOT_R = 16, 17, 18, 19  # tip columns after the key joints

# (from, to, radius at from, radius at to, colour) with radii in body scales. Left limbs blue,
# right limbs orange, so "left" and "right" can be read off the video.
_TRUNK = (196, 186, 172)
_LEFT = (86, 128, 196)
_RIGHT = (212, 128, 72)
_LIMBS: tuple[tuple[int, int, float, float, tuple[int, int, int]], ...] = (
    (_K["pelvis"], _K["spine"], 0.070, 0.072, _TRUNK),
    (_K["spine"], _K["neck"], 0.072, 0.062, _TRUNK),
    (_K["l_hip"], _K["r_hip"], 0.052, 0.052, _TRUNK),
    (_K["l_shoulder"], _K["r_shoulder"], 0.036, 0.036, _TRUNK),
    (_K["neck"], _K["head"], 0.026, 0.026, _TRUNK),
    (_K["l_shoulder"], _K["l_elbow"], 0.030, 0.026, _LEFT),
    (_K["l_elbow"], _K["l_wrist"], 0.025, 0.020, _LEFT),
    (_K["l_wrist"], _HAND_L, 0.019, 0.014, _LEFT),
    (_K["r_shoulder"], _K["r_elbow"], 0.030, 0.026, _RIGHT),
    (_K["r_elbow"], _K["r_wrist"], 0.025, 0.020, _RIGHT),
    (_K["r_wrist"], _HAND_R, 0.019, 0.014, _RIGHT),
    (_K["l_hip"], _K["l_knee"], 0.045, 0.034, _LEFT),
    (_K["l_knee"], _K["l_ankle"], 0.033, 0.024, _LEFT),
    (_K["l_ankle"], _FOOT_L, 0.024, 0.018, _LEFT),
    (_K["r_hip"], _K["r_knee"], 0.045, 0.034, _RIGHT),
    (_K["r_knee"], _K["r_ankle"], 0.033, 0.024, _RIGHT),
    (_K["r_ankle"], _FOOT_R, 0.024, 0.018, _RIGHT),
)
_HEAD_RADIUS = 0.062  # body scales (~11 cm on a 1.7 m person)
_HEAD_COLOUR = (206, 194, 178)
# Nested layers: radius fractions of the capsule; the first is the outline (drawn 1 px wider).
_LAYERS = (1.0, 1.0, 0.66, 0.34)
_MAX_HIGHLIGHT = 0.8  # how far (in radii) the brightest band may sit off the axis
_AMBIENT = 0.38
_DIFFUSE = 0.72
_OUTLINE = 0.32  # outline intensity


@dataclass(frozen=True)
class RenderConfig:
    """How a clip is drawn.

    Attributes
    ----------
    width, height : int
        Output size in pixels (even numbers, as H.264 in yuv420p needs).
    max_fps : float or None
        Frame rate cap; clips recorded faster are resampled to this rate. None (the default)
        keeps the clip's own rate: the video has exactly the BVH's frames, so a frame stepped
        on the segment page is a motion-capture frame.
    supersample : int
        Draw at this multiple of the size and downsample (box filter): antialiasing at about
        ``supersample**2`` times the drawing cost.
    fov_deg : float
        Vertical field of view.
    elevation_deg : float
        Camera pitch below the horizontal.
    azimuth_deg : float
        Camera direction relative to the figure's initial facing (0 = straight in front,
        positive = towards the figure's left).
    distance : float
        Camera distance to its target, in body scales.
    follow_s : float
        Gaussian smoothing (sigma, seconds) of the pelvis path the camera follows.
    grid_spacing : float
        Floor grid spacing, in body scales.
    grid_radius : float
        The grid covers a disc of this radius (body scales) around the camera target, fading
        out towards its edge.
    light : tuple of float
        Direction towards the light in camera coordinates (x right, y up, z towards the
        viewer); normalised here.
    """

    width: int = 640
    height: int = 360
    max_fps: float | None = None
    supersample: int = 1
    fov_deg: float = 40.0
    elevation_deg: float = 14.0
    azimuth_deg: float = 35.0
    distance: float = 2.5
    follow_s: float = 0.5
    grid_spacing: float = 0.4
    grid_radius: float = 3.0
    light: tuple[float, float, float] = (-0.45, 0.7, 0.55)

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16 or self.width % 2 or self.height % 2:
            raise ValueError(
                f"width and height must be even and >= 16 (got {self.width}x{self.height})"
            )
        if not 1 <= self.supersample <= 4:
            raise ValueError(f"supersample must be 1..4 (got {self.supersample})")
        if self.max_fps is not None and not (math.isfinite(self.max_fps) and self.max_fps > 0):
            raise ValueError(f"max_fps must be positive (got {self.max_fps})")
        if not 5.0 <= self.fov_deg <= 120.0:
            raise ValueError(f"fov_deg must be in [5, 120] (got {self.fov_deg})")
        if not -10.0 <= self.elevation_deg <= 80.0:
            raise ValueError(f"elevation_deg must be in [-10, 80] (got {self.elevation_deg})")
        if self.distance <= 0 or self.grid_spacing <= 0 or self.grid_radius <= 0:
            raise ValueError(
                "distance, grid_spacing and grid_radius must be positive (got "
                f"{self.distance}, {self.grid_spacing}, {self.grid_radius})"
            )
        if np.linalg.norm(self.light) < 1e-9:
            raise ValueError(f"light must be a nonzero direction (got {self.light})")


PIXEL_FORMATS = frozenset({"rgb24", "rgb0", "yuv420p"})


def output_fps(fps: float, max_fps: float | None) -> float:
    """Frame rate of the rendering: the clip's own, capped at ``max_fps`` if one is set.

    A clip at the cap up to the rounding of its BVH frame time (``1 / 0.0333333`` is
    30.0000003) keeps its own rate, so it is not resampled for a rounding error.
    """
    if max_fps is None:
        return float(fps)
    fps, max_fps = float(fps), float(max_fps)
    return fps if fps <= max_fps * (1 + 1e-4) else max_fps


class MotionRenderer:
    """Prepared scene of one clip; :meth:`frames` draws it.

    Parameters
    ----------
    motion : Motion
        At least one frame; its rig must map to the key joints.
    config : RenderConfig

    Attributes
    ----------
    fps : float
        Frame rate of the rendering.
    n_frames : int
        Number of rendered frames (times ``k / fps`` within the clip).
    up : array, shape (3,)
        The motion's up axis in file coordinates.
    body_scale : float
        Trunk plus mean leg length, in file units.

    Raises
    ------
    RigMappingError
        If the key joints cannot be found.
    ValueError
        If the clip has no frames or the skeleton has no size.
    """

    def __init__(self, motion: Motion, config: RenderConfig | None = None) -> None:
        self.config = config or RenderConfig()
        if motion.n_frames < 1:
            raise ValueError("motion has no frames")
        points, self.body_scale, self.up = _body_points(motion)
        self.fps = output_fps(motion.fps, self.config.max_fps)
        if self.fps == motion.fps:
            # One video frame per BVH frame: a frame stepped on the segment page is a frame.
            self.n_frames = motion.n_frames
        else:
            # Times k / fps up to the last BVH frame's time. BVH files round the frame time
            # (0.0166667), so a relative tolerance keeps the last frame an exact multiple hits.
            last_time = (motion.n_frames - 1) * motion.frame_time
            self.n_frames = int(math.floor(last_time * self.fps * (1 + 1e-5) + 1e-6)) + 1
        self._points = resample_linear(points, motion.frame_time, self.fps, self.n_frames)
        self._camera = _Camera.follow(self._points, self.body_scale, self.fps, self.config)
        self._background: dict[tuple[int, bool], Image.Image] = {}

    # --- public -----------------------------------------------------------------------------

    def frames(
        self,
        start: int = 0,
        stop: int | None = None,
        *,
        pixel_format: str = "rgb24",
        chunk: int = 128,
    ) -> Iterator[NDArray[np.uint8]]:
        """Rendered frames ``start .. stop - 1``.

        Parameters
        ----------
        start, stop : int
            Frame range (clipped to the clip).
        pixel_format : {"rgb24", "rgb0", "yuv420p"}
            ``rgb0`` adds a padding byte per pixel: Pillow's own layout, so handing frames
            over costs a copy instead of a repacking (half the time at 640x360).
            ``yuv420p`` is what the H.264 encoder takes: the frame is drawn in BT.601
            limited-range Y'CbCr colours (the conversion ffmpeg applies to RGB input) and
            handed over as planes, full-size Y then Cb and Cr at half size in each direction
            (each pixel of those the lower-right one of its 2x2 block).
        chunk : int
            Frames whose geometry is computed at once (bounds memory on long clips).

        Yields
        ------
        array, shape (height, width, 3), (height, width, 4) or (height * 3 // 2, width), uint8
            C-contiguous, a fresh array per frame (read-only for ``yuv420p``).
        """
        if pixel_format not in PIXEL_FORMATS:
            raise ValueError(
                f"pixel_format must be one of {sorted(PIXEL_FORMATS)} (got {pixel_format!r})"
            )
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        ycbcr = pixel_format == "yuv420p"
        ss = self.config.supersample
        for lo in range(max(start, 0), stop, chunk):
            for image in self._draw_chunk(lo, min(lo + chunk, stop), ss, ycbcr=ycbcr):
                if ycbcr:
                    yield _planes_420(image)
                else:
                    yield np.asarray(image if pixel_format == "rgb0" else image.convert("RGB"))

    def frame(self, index: int, *, supersample: int | None = None) -> NDArray[np.uint8]:
        """One frame, shape (height, width, 3), optionally with more antialiasing."""
        if not 0 <= index < self.n_frames:
            raise ValueError(f"frame index {index} outside 0..{self.n_frames - 1}")
        ss = self.config.supersample if supersample is None else supersample
        if not 1 <= ss <= 4:
            raise ValueError(f"supersample must be 1..4 (got {ss})")
        return np.asarray(next(self._draw_chunk(index, index + 1, ss)).convert("RGB"))

    def poster_index(self) -> int:
        """A representative frame: the pose farthest from the clip's mean pose.

        Poses are the key joints relative to the pelvis; only the middle 80 % of the clip is
        considered, so a T-pose or a fade-in at either end is never chosen.
        """
        rel = self._points[:, :16] - self._points[:, _K["pelvis"] : _K["pelvis"] + 1]
        distance = np.linalg.norm(rel - rel.mean(axis=0), axis=-1).sum(axis=1)
        lo = int(0.1 * self.n_frames)
        hi = max(lo + 1, int(math.ceil(0.9 * self.n_frames)))
        return lo + int(np.argmax(distance[lo:hi]))

    # --- drawing ----------------------------------------------------------------------------

    def _background_image(self, ss: int, ycbcr: bool) -> Image.Image:
        if (ss, ycbcr) not in self._background:
            rgb = _background(self._camera, self.config, ss)
            pixels = _to_ycbcr(rgb) if ycbcr else rgb
            image = Image.fromarray(np.ascontiguousarray(pixels), "RGB").convert("RGBX")
            self._background[ss, ycbcr] = image
        return self._background[ss, ycbcr]

    def _draw_chunk(
        self, lo: int, hi: int, ss: int, *, ycbcr: bool = False
    ) -> Iterator[Image.Image]:
        """RGBX images of frames lo..hi-1, drawn at ``ss`` times the size and reduced.

        With ``ycbcr`` the three channels hold Y', Cb and Cr (:func:`_to_ycbcr`) instead of RGB.
        """
        cfg = self.config
        cam = self._camera
        pts = cam.to_camera(self._points[lo:hi], lo)  # (n, P, 3)
        limbs = _limb_geometry(pts, cam, self.body_scale, ss)
        head = _head_geometry(pts, cam, self.body_scale, ss)
        grid = _grid_geometry(cam, lo, hi, self.body_scale, cfg, ss)
        shadow = _shadow_geometry(self._points[lo:hi], cam, lo, self.body_scale, ss)
        order = np.argsort(-np.concatenate([limbs.depth, head.depth[:, None]], axis=1), axis=1)
        background = self._background_image(ss, ycbcr)
        colour = _to_ycbcr if ycbcr else _identity
        n_limbs = len(_LIMBS)
        lines = grid.segments.tolist()
        levels = grid.levels.tolist()
        visibles = grid.visible.tolist()
        palette = [tuple(c) for c in colour(np.array(_GRID_PALETTE)).tolist()]
        shadow_colour, nose_colour = (tuple(c) for c in colour(np.array([_SHADOW, _NOSE])).tolist())
        head_colours = [tuple(c) for c in colour(np.array(head.colours)).tolist()]
        shadow_pts = shadow.tolist()
        outlines = limbs.outlines.tolist()
        colours = colour(limbs.colours).tolist()
        head_boxes = head.boxes.tolist()
        nose = head.nose.tolist()
        nose_visible = head.nose_visible.tolist()
        line_width = ss
        for f in range(hi - lo):
            image = background.copy()
            draw = ImageDraw.Draw(image)
            for segment, level, visible in zip(lines[f], levels[f], visibles[f], strict=True):
                if visible:
                    draw.line(segment, fill=palette[level], width=line_width)
            draw.polygon(shadow_pts[f], fill=shadow_colour)
            for item in order[f].tolist():
                if item < n_limbs:
                    for outline, fill in zip(outlines[f][item], colours[f][item], strict=True):
                        draw.polygon(outline, fill=tuple(fill))
                else:
                    for box, fill in zip(head_boxes[f], head_colours, strict=True):
                        draw.ellipse(box, fill=fill)
                    if nose_visible[f]:
                        draw.ellipse(nose[f], fill=nose_colour)
            yield image.reduce(ss) if ss > 1 else image


# --- skeleton -------------------------------------------------------------------------------


def _descendants(parents: list[int], root: int) -> list[int]:
    out = []
    for j in range(root + 1, len(parents)):
        k = parents[j]
        while k > root:
            k = parents[k]
        if k == root:
            out.append(j)
    return out


def _tip(motion: Motion, joint: int) -> int:
    """The end of the longest OFFSET chain below ``joint`` (``joint`` itself if a leaf)."""
    parents = [j.parent for j in motion.joints]
    best, best_length = joint, 0.0
    for j in _descendants(parents, joint):
        length, k = 0.0, j
        while k != joint:
            length += float(np.linalg.norm(motion.joints[k].offset))
            k = parents[k]
        if length > best_length:
            best, best_length = j, length
    return best


def _body_points(motion: Motion) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
    """Key joints and hand/foot tips, Y-up, shape (n_frames, 20, 3); body scale; up axis."""
    key = map_key_joints(motion.joint_names)
    parents = [j.parent for j in motion.joints]
    tips = [_tip(motion, key[k]) for k in ("l_wrist", "r_wrist", "l_ankle", "r_ankle")]
    trunk_path = bone_path(parents, key["pelvis"], key["head"])
    leg_paths = [bone_path(parents, key[f"{s}_hip"], key[f"{s}_ankle"]) for s in "lr"]
    bones = sorted({j for p in [trunk_path, *leg_paths] for j in p})
    columns = [key[k] for k in KEY_JOINTS] + tips
    wanted = list(dict.fromkeys(columns + bones + [parents[j] for j in bones]))
    col = {j: c for c, j in enumerate(wanted)}
    positions, _ = forward_kinematics(motion, joints=wanted)
    length = {
        j: float(
            np.median(np.linalg.norm(positions[:, col[j]] - positions[:, col[parents[j]]], axis=-1))
        )
        for j in bones
    }
    scale = sum(length[j] for j in trunk_path) + 0.5 * sum(length[j] for p in leg_paths for j in p)
    if not (math.isfinite(scale) and scale > 1e-9):
        raise ValueError(f"skeleton has no size (body scale {scale}; all OFFSETs zero?)")
    points = positions[:, [col[j] for j in columns]]
    feet = 0.5 * (points[:, _K["l_ankle"]] + points[:, _K["r_ankle"]])
    up = detect_up_axis(points[:, _K["head"]], feet)
    points = points @ rotation_to_y_up(up).T
    return np.ascontiguousarray(points), scale, up


def _forward(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit facing directions on the floor, shape (n, 3) (left x up; zero where undefined)."""
    across = (points[:, _K["l_hip"]] - points[:, _K["r_hip"]]) + (
        points[:, _K["l_shoulder"]] - points[:, _K["r_shoulder"]]
    )
    forward = np.stack([-across[:, 2], np.zeros(len(across)), across[:, 0]], axis=1)
    norm = np.linalg.norm(forward, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):  # zero rows stay zero below
        unit = np.where(norm > 1e-9, forward / norm, 0.0)
    return unit


# --- camera ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Camera:
    """A camera of fixed orientation whose position follows a path, one per frame."""

    rotation: NDArray[np.float64]  # (3, 3): rows right, up, back (towards the viewer)
    positions: NDArray[np.float64]  # (n_frames, 3)
    focal: float  # pixels at supersample 1
    width: int
    height: int
    floor: float  # y of the floor
    light: NDArray[np.float64]  # (3,) world direction towards the light

    @classmethod
    def follow(
        cls, points: NDArray[np.float64], scale: float, fps: float, cfg: RenderConfig
    ) -> _Camera:
        n = points.shape[0]
        forward = _forward(points)
        first = forward[: max(1, int(round(fps)))].sum(axis=0)
        if np.linalg.norm(first) < 1e-9:
            first = forward.sum(axis=0)
        if np.linalg.norm(first) < 1e-9:
            first = np.array([0.0, 0.0, 1.0])
        facing = math.atan2(first[0], first[2])  # yaw of the facing, 0 = +Z, towards +X
        azimuth = facing + math.radians(cfg.azimuth_deg)
        elevation = math.radians(cfg.elevation_deg)
        # From the target towards the camera.
        back = np.array(
            [
                math.sin(azimuth) * math.cos(elevation),
                math.sin(elevation),
                math.cos(azimuth) * math.cos(elevation),
            ]
        )
        right = np.cross(-back, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, -back)
        rotation = np.stack([right, up, back])

        # Floor: the lowest joint of the clip (robust to a glitch frame), less a foot radius.
        lowest = points[:, :, 1].min(axis=1)
        floor = float(np.percentile(lowest, 2)) - 0.02 * scale
        pelvis = smooth_keeping_trends(points[:, _K["pelvis"]], cfg.follow_s * fps)
        target = np.stack([pelvis[:, 0], np.full(n, floor + 0.56 * scale), pelvis[:, 2]], axis=1)
        positions = target + cfg.distance * scale * back
        focal = 0.5 * cfg.height / math.tan(math.radians(cfg.fov_deg) / 2)
        light = np.asarray(cfg.light, dtype=np.float64)
        light = (light / np.linalg.norm(light)) @ rotation  # camera -> world
        return cls(rotation, positions, focal, cfg.width, cfg.height, floor, light)

    def to_camera(self, points: NDArray[np.float64], start: int) -> NDArray[np.float64]:
        """World points (n, P, 3) of frames ``start..`` -> camera coordinates (x, y, depth)."""
        n = points.shape[0]
        rel = points - self.positions[start : start + n, None, :]
        cam = rel @ self.rotation.T
        cam[..., 2] *= -1.0  # depth along the viewing direction
        return cam

    def project(
        self, cam: NDArray[np.float64], ss: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Camera points (..., 3) -> pixel coordinates (..., 2) and pixels per unit (...)."""
        depth = np.maximum(cam[..., 2], 1e-6)
        f = self.focal * ss / depth
        xy = np.empty(cam.shape[:-1] + (2,))
        xy[..., 0] = 0.5 * self.width * ss + cam[..., 0] * f
        xy[..., 1] = 0.5 * self.height * ss - cam[..., 1] * f
        return xy, f


# --- geometry of one chunk of frames --------------------------------------------------------


@dataclass(frozen=True)
class _Limbs:
    outlines: NDArray[np.float64]  # (n, L, layers, 2 * 2 * _ARC) capsule polygon vertices
    colours: NDArray[np.int64]  # (n, L, layers, 3)
    depth: NDArray[np.float64]  # (n, L)


_LIMB_A = np.array([a for a, _, _, _, _ in _LIMBS])
_LIMB_B = np.array([b for _, b, _, _, _ in _LIMBS])
_LIMB_RADII = np.array([[ra, rb] for _, _, ra, rb, _ in _LIMBS])
_LIMB_COLOURS = np.array([c for *_, c in _LIMBS], dtype=np.float64)
_LAYER_RHO = np.array(_LAYERS)
_ARC = 7  # vertices per half-circle cap (max error 3.4 % of the radius)
_ARC_COS = np.cos(np.linspace(0.0, np.pi, _ARC))[:, None]
_ARC_SIN = np.sin(np.linspace(0.0, np.pi, _ARC))[:, None]
_SHADOW = (170, 174, 180)
_NOSE = (96, 76, 66)


def _band_intensity(
    s: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Lambert intensity at cross-section position s with light components a (w), b (v_perp)."""
    normal_b = np.sqrt(np.clip(1.0 - s * s, 0.0, 1.0))
    intensity: NDArray[np.float64] = _AMBIENT + _DIFFUSE * np.maximum(0.0, s * a + normal_b * b)
    return intensity


def _layer_offsets_and_colours(
    highlight: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per layer: centre offset (radii) and intensity. Inputs shape (...); outputs (..., K).

    Layer k is a disc/strip of half-width rho_k centred at c_k = (1 - rho_k) s*; it stays
    visible on the shadow side between its own edge and the next layer's, and takes the
    intensity at the middle of that band; the innermost takes its centre's.
    """
    rho = _LAYER_RHO[1:]
    centres = (1.0 - rho) * highlight[..., None]
    side = np.where(highlight[..., None] >= 0, -1.0, 1.0)
    edges = centres + side * rho
    mids = np.concatenate([0.5 * (edges[..., :-1] + edges[..., 1:]), centres[..., -1:]], -1)
    intensity = _band_intensity(mids, a[..., None], b[..., None])
    outline = np.full(highlight.shape + (1,), _OUTLINE)
    zero = np.zeros(highlight.shape + (1,))
    return np.concatenate([zero, centres], -1), np.concatenate([outline, intensity], -1)


def _limb_geometry(pts: NDArray[np.float64], cam: _Camera, scale: float, ss: int) -> _Limbs:
    a3, b3 = pts[:, _LIMB_A], pts[:, _LIMB_B]  # (n, L, 3) camera coordinates
    a2, fa = cam.project(a3, ss)
    b2, fb = cam.project(b3, ss)
    ra = _LIMB_RADII[:, 0] * scale * fa  # (n, L) pixels
    rb = _LIMB_RADII[:, 1] * scale * fb

    # Shading in camera coordinates (the light is fixed there): light = (lx, ly, lz).
    light = cam.rotation @ cam.light
    axis = b3 - a3
    axis[..., 2] *= -1.0  # back to a right-handed frame with z towards the viewer
    length = np.linalg.norm(axis, axis=-1, keepdims=True)
    u = np.where(length > 1e-9 * scale, axis / np.maximum(length, 1e-12), [0.0, 1.0, 0.0])
    mid = 0.5 * (a3 + b3)
    view = np.stack([-mid[..., 0], -mid[..., 1], mid[..., 2]], axis=-1)  # towards the camera
    view /= np.maximum(np.linalg.norm(view, axis=-1, keepdims=True), 1e-12)
    v_perp = view - np.sum(view * u, axis=-1, keepdims=True) * u
    v_norm = np.linalg.norm(v_perp, axis=-1, keepdims=True)
    v_perp = np.where(v_norm > 1e-6, v_perp / np.maximum(v_norm, 1e-12), [0.0, 0.0, 1.0])
    w = np.cross(u, v_perp)
    la, lb = w @ light, v_perp @ light
    norm = np.hypot(la, lb)
    highlight = np.where(lb > 0, la / np.maximum(norm, 1e-12), np.sign(la) * _MAX_HIGHLIGHT).clip(
        -_MAX_HIGHLIGHT, _MAX_HIGHLIGHT
    )
    offsets, intensity = _layer_offsets_and_colours(highlight, la, lb)

    # Screen perpendicular of the projected axis, pointing along w's projection (y down).
    d = b2 - a2
    d_len = np.linalg.norm(d, axis=-1, keepdims=True)
    perp = np.where(
        d_len > 1e-6, np.stack([-d[..., 1], d[..., 0]], -1) / np.maximum(d_len, 1e-12), [1.0, 0.0]
    )
    w_screen = np.stack([w[..., 0], -w[..., 1]], -1)
    perp *= np.where(np.sum(perp * w_screen, -1, keepdims=True) < 0, -1.0, 1.0)

    # A limb whose projection is shorter than the difference of its end radii is one disc:
    # the larger end's (else the capsule outline would cross itself).
    disc = d_len[..., 0] <= np.abs(ra - rb) + 1e-6
    a_bigger = ra >= rb
    big = np.where(a_bigger[..., None], a2, b2)
    r_big = np.maximum(ra, rb)
    a2 = np.where(disc[..., None], big, a2)
    b2 = np.where(disc[..., None], big, b2)
    ra = np.where(disc, r_big, ra)
    rb = np.where(disc, r_big, rb)
    along = np.where(
        d_len > 1e-6, d / np.maximum(d_len, 1e-12), np.stack([perp[..., 1], -perp[..., 0]], -1)
    )

    grow = np.zeros(len(_LAYER_RHO))
    grow[0] = 1.0 * ss  # the outline is a pixel wider than the body
    # (n, L, K, 2) centres of each layer at each end, (n, L, K) radii.
    ca = a2[:, :, None] + (offsets * ra[..., None])[..., None] * perp[:, :, None]
    cb = b2[:, :, None] + (offsets * rb[..., None])[..., None] * perp[:, :, None]
    rad_a = _LAYER_RHO * ra[..., None] + grow
    rad_b = _LAYER_RHO * rb[..., None] + grow
    # Outline: half circle around end a (from +perp behind a to -perp), then around end b.
    p, t = perp[:, :, None, None], along[:, :, None, None]  # (n, L, 1, 1, 2)
    cap_a = ca[..., None, :] + rad_a[..., None, None] * (_ARC_COS * p - _ARC_SIN * t)
    cap_b = cb[..., None, :] + rad_b[..., None, None] * (-_ARC_COS * p + _ARC_SIN * t)
    n, n_limbs = a2.shape[:2]
    outlines = np.concatenate([cap_a, cap_b], axis=-2).reshape(n, n_limbs, len(_LAYER_RHO), -1)
    colours = np.clip(_LIMB_COLOURS[None, :, None, :] * intensity[..., None], 0, 255).astype(
        np.int64
    )
    depth = 0.5 * (a3[..., 2] + b3[..., 2])
    return _Limbs(outlines, colours, depth)


@dataclass(frozen=True)
class _Head:
    boxes: NDArray[np.float64]  # (n, K, 4)
    colours: list[tuple[int, int, int]]  # per layer (constant: camera and light are fixed)
    nose: NDArray[np.float64]  # (n, 4)
    nose_visible: NDArray[np.bool_]  # (n,)
    depth: NDArray[np.float64]  # (n,)


def _head_geometry(pts: NDArray[np.float64], cam: _Camera, scale: float, ss: int) -> _Head:
    head, neck = pts[:, _K["head"]], pts[:, _K["neck"]]
    direction = head - neck
    direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)
    radius = _HEAD_RADIUS * scale
    centre = head + 0.6 * radius * direction
    c2, f = cam.project(centre, ss)
    r = radius * f  # (n,)

    light = cam.rotation @ cam.light  # camera frame, z towards the viewer
    planar = float(np.linalg.norm(light[:2]))
    hl = light[:2] if light[2] > 0 else light[:2] / max(planar, 1e-12)
    hl = hl * min(1.0, _MAX_HIGHLIGHT / max(float(np.linalg.norm(hl)), 1e-12))
    hl_dir = hl / max(float(np.linalg.norm(hl)), 1e-12)
    rho = _LAYER_RHO[1:]
    centres = (1.0 - rho)[:, None] * hl[None, :]  # (K, 2) in radii, y up
    edges = centres - rho[:, None] * hl_dir[None, :]
    mids = np.concatenate([0.5 * (edges[:-1] + edges[1:]), centres[-1:]], axis=0)
    nz = np.sqrt(np.clip(1.0 - np.sum(mids * mids, axis=1), 0.0, 1.0))
    intensity = _AMBIENT + _DIFFUSE * np.maximum(0.0, mids @ light[:2] + nz * light[2])
    intensity = np.concatenate([[_OUTLINE], intensity])
    colours = [_rgb(np.asarray(_HEAD_COLOUR) * i) for i in intensity]
    offsets = np.concatenate([[[0.0, 0.0]], centres])  # (K+1, 2)
    rad = _LAYER_RHO[None, :] * r[:, None]  # (n, K+1)
    rad[:, 0] += ss
    cx = c2[:, None, 0] + offsets[None, :, 0] * r[:, None]
    cy = c2[:, None, 1] - offsets[None, :, 1] * r[:, None]
    boxes = np.stack([cx - rad, cy - rad, cx + rad, cy + rad], axis=-1)

    # The face: a dot on the sphere in the body's facing direction, when it faces the camera.
    # Right-handed camera frame (z towards the viewer) for the cross product: forward = left x up.
    flip = np.array([1.0, 1.0, -1.0])
    left = (pts[:, _K["l_shoulder"]] - pts[:, _K["r_shoulder"]]) + (
        pts[:, _K["l_hip"]] - pts[:, _K["r_hip"]]
    )
    forward = np.cross(left * flip, cam.rotation[:, 1]) * flip  # world up in camera axes
    forward /= np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-12)
    nose3 = centre + 0.85 * radius * forward
    n2, fn = cam.project(nose3, ss)
    nr = 0.26 * radius * fn
    nose = np.stack([n2[:, 0] - nr, n2[:, 1] - nr, n2[:, 0] + nr, n2[:, 1] + nr], axis=-1)
    visible = nose3[:, 2] < centre[:, 2] - 0.2 * radius
    return _Head(boxes, colours, nose, visible, centre[:, 2])


@dataclass(frozen=True)
class _Grid:
    segments: NDArray[np.float64]  # (n, S, 4) pixel end points
    levels: NDArray[np.int64]  # (n, S) fade level, an index into the grid palette
    visible: NDArray[np.bool_]  # (n, S)


_GRID_PIECES = 3  # each grid line is drawn in this many pieces, fading out with distance
_GRID_COLOUR = np.array([150.0, 157.0, 170.0])


def _floor_colour(t: NDArray[np.float64]) -> NDArray[np.float64]:
    near, far = np.array([200.0, 204.0, 210.0]), np.array([226.0, 230.0, 236.0])
    colour: NDArray[np.float64] = near + (far - near) * t[..., None]
    return colour


def _rgb(colour: NDArray[np.float64]) -> tuple[int, int, int]:
    r, g, b = (int(v) for v in np.clip(colour, 0, 255))
    return r, g, b


def _grid_geometry(
    cam: _Camera, lo: int, hi: int, scale: float, cfg: RenderConfig, ss: int
) -> _Grid:
    """Grid lines x = i h and z = i h on the floor, clipped to a disc around the target."""
    spacing, radius = cfg.grid_spacing * scale, cfg.grid_radius * scale
    n_half = int(math.ceil(radius / spacing))
    offsets = np.arange(-n_half, n_half + 1)  # (M,)
    target = cam.positions[lo:hi] - cfg.distance * scale * cam.rotation[2]  # (n, 3)
    pieces = np.linspace(-1.0, 1.0, _GRID_PIECES + 1)
    segments, fades = [], []
    for axis in (0, 2):
        other = 2 - axis
        base = np.floor(target[:, axis] / spacing)[:, None] + offsets[None, :]
        coord = base * spacing  # (n, M) line positions along `axis`
        dist = coord - target[:, axis, None]
        half = np.sqrt(np.clip(radius**2 - dist**2, 0.0, None))  # chord half-length
        t = pieces[None, None, :] * half[..., None]  # (n, M, P+1) along the chord
        p = np.empty(t.shape + (3,))
        p[..., axis] = coord[..., None]
        p[..., 1] = cam.floor
        p[..., other] = target[:, other, None, None] + t
        # Fade by the distance of each piece's middle from the target.
        t_mid = 0.5 * (pieces[:-1] + pieces[1:])
        r_mid = np.sqrt(dist[..., None] ** 2 + (t_mid[None, None, :] * half[..., None]) ** 2)
        segments.append(np.stack([p[..., :-1, :], p[..., 1:, :]], axis=-2))  # (n,M,P,2,3)
        fades.append(r_mid / radius)
    seg = np.concatenate(segments, axis=1).reshape(hi - lo, -1, 2, 3)
    fade = np.concatenate(fades, axis=1).reshape(hi - lo, -1)
    cam_pts = cam.to_camera(seg.reshape(hi - lo, -1, 3), lo).reshape(seg.shape)
    # Clip each segment to depth >= near.
    near = 0.1 * scale
    z0, z1 = cam_pts[..., 0, 2], cam_pts[..., 1, 2]
    visible = (np.maximum(z0, z1) > near) & (fade < 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):  # parallel to the near plane: unused
        s = np.clip((near - z0) / (z1 - z0), 0.0, 1.0)
    start = np.where(
        (z0 < near)[..., None],
        cam_pts[..., 0, :] + s[..., None] * (cam_pts[..., 1, :] - cam_pts[..., 0, :]),
        cam_pts[..., 0, :],
    )
    end = np.where(
        (z1 < near)[..., None],
        cam_pts[..., 0, :] + s[..., None] * (cam_pts[..., 1, :] - cam_pts[..., 0, :]),
        cam_pts[..., 1, :],
    )
    xy0, _ = cam.project(start, ss)
    xy1, _ = cam.project(end, ss)
    # Pillow steps through every pixel of a line, on the image or not, and pieces near the
    # camera project thousands of pixels off it (CMU 001_01: ~88000 steps a frame for ~90
    # pieces, ~7000 for the ~54 left on the image once clipped): clip them first.
    xy0, xy1, on_image = _clip_segments(xy0, xy1, cfg.width * ss, cfg.height * ss)
    level = np.clip((fade * _FADE_LEVELS).astype(np.int64), 0, _FADE_LEVELS - 1)
    return _Grid(np.concatenate([xy0, xy1], axis=-1), level, visible & on_image)


def _clip_segments(
    xy0: NDArray[np.float64], xy1: NDArray[np.float64], width: int, height: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Clip segments xy0 -> xy1 (..., 2) to the image, a pixel beyond its edges (Liang-Barsky).

    Returns the clipped end points and whether anything of each segment is left.
    """
    d = xy1 - xy0
    lo, hi = np.array([-1.0, -1.0]), np.array([width, height], dtype=np.float64)
    t0 = np.zeros(d.shape[:-1])
    t1 = np.ones(d.shape[:-1])
    inside = np.ones(d.shape[:-1], dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):  # d == 0: handled by `parallel`
        for k in range(2):
            parallel = d[..., k] == 0.0
            inside &= ~parallel | ((xy0[..., k] >= lo[k]) & (xy0[..., k] <= hi[k]))
            ta = (lo[k] - xy0[..., k]) / d[..., k]  # where the line crosses the low edge
            tb = (hi[k] - xy0[..., k]) / d[..., k]
            enter, leave = np.minimum(ta, tb), np.maximum(ta, tb)
            t0 = np.where(parallel, t0, np.maximum(t0, enter))
            t1 = np.where(parallel, t1, np.minimum(t1, leave))
    inside &= t0 <= t1
    return xy0 + t0[..., None] * d, xy0 + t1[..., None] * d, inside


_FADE_LEVELS = 6


def _grid_palette() -> list[tuple[int, int, int]]:
    out = []
    for k in range(_FADE_LEVELS):
        t = (k + 0.5) / _FADE_LEVELS
        floor = _floor_colour(np.array(0.3))
        out.append(_rgb(_GRID_COLOUR + (floor - _GRID_COLOUR) * t**1.5))
    return out


def _shadow_geometry(
    points: NDArray[np.float64], cam: _Camera, lo: int, scale: float, ss: int
) -> NDArray[np.float64]:
    """A soft-edged blob under the pelvis on the floor: polygon vertices (n, 2 * V)."""
    angles = np.linspace(0.0, 2.0 * np.pi, 20, endpoint=False)
    pelvis = points[:, _K["pelvis"]]
    ring = np.zeros((len(pelvis), len(angles), 3))
    ring[..., 0] = pelvis[:, 0, None] + 0.22 * scale * np.cos(angles)
    ring[..., 1] = cam.floor
    ring[..., 2] = pelvis[:, 2, None] + 0.22 * scale * np.sin(angles)
    xy, _ = cam.project(cam.to_camera(ring, lo), ss)
    return xy.reshape(len(pelvis), -1)


def _background(cam: _Camera, cfg: RenderConfig, ss: int) -> NDArray[np.uint8]:
    """Sky above the horizon, a floor fading towards it; fixed because the camera never turns."""
    width, height = cfg.width * ss, cfg.height * ss
    f = cam.focal * ss
    elevation = math.radians(cfg.elevation_deg)
    horizon = 0.5 * height - f * math.tan(elevation)
    rows = np.arange(height) + 0.5
    sky_top, sky_low = np.array([176.0, 194.0, 216.0]), np.array([222.0, 230.0, 238.0])
    t_sky = np.clip(rows / max(horizon, 1.0), 0.0, 1.0)[:, None]
    sky = sky_top + (sky_low - sky_top) * t_sky
    # Floor rows: the angle below the horizon maps to distance; fade with it.
    below = np.clip((rows - horizon) / (height - horizon), 1e-3, 1.0)
    floor = _floor_colour(np.clip(1.0 - below, 0.0, 1.0) ** 3)
    column = np.where((rows < horizon)[:, None], sky, floor)
    return np.broadcast_to(column[:, None, :], (height, width, 3)).astype(np.uint8)


# BT.601 limited-range R'G'B' -> Y'CbCr (Y' in 16..235, Cb and Cr in 16..240 around 128): what
# ffmpeg's swscale applies by default when it turns RGB input into yuv420p for libx264, so
# drawing in these colours gives the same video without that per-pixel conversion.
_YCBCR = (
    np.array([[65.481, 128.553, 24.966], [-37.797, -74.203, 112.0], [112.0, -93.786, -18.214]])
    / 255.0
)
_YCBCR_OFFSET = np.array([16.0, 128.0, 128.0])


def _to_ycbcr(rgb: NDArray[np.integer]) -> NDArray[np.uint8]:
    """8-bit RGB colours (..., 3) -> 8-bit Y'CbCr (..., 3)."""
    ycbcr: NDArray[np.float64] = np.rint(rgb @ _YCBCR.T + _YCBCR_OFFSET)
    return np.clip(ycbcr, 0, 255).astype(np.uint8)


def _identity(rgb: NDArray[np.integer]) -> NDArray[np.integer]:
    return rgb


def _planes_420(image: Image.Image) -> NDArray[np.uint8]:
    """An image in Y'CbCr colours (RGBX layout) -> yuv420p planes stacked as (h * 3 // 2, w).

    Pillow's raw packers cut each plane out in one C pass (~0.06 ms a frame at 640x360,
    against ~0.18 ms for numpy slices of ``np.asarray(image)``, itself a copy). Chroma is the
    nearest-neighbour half-size image, the lower-right sample of each 2x2 block: the figure and
    floor are flat colours, so averaging (Pillow's ``reduce(2)``, ~0.2 ms) would only soften
    their edges.
    """
    width, height = image.size
    half = image.resize((width // 2, height // 2), Image.Resampling.NEAREST)
    planes = [image.tobytes("raw", "R"), half.tobytes("raw", "G"), half.tobytes("raw", "B")]
    return np.frombuffer(b"".join(planes), np.uint8).reshape(height * 3 // 2, width)


_GRID_PALETTE = _grid_palette()
