"""The renderer (pure frames) and the media writer (MP4 + poster, atomic)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.clips import media
from app.demo.synthetic import make_motion
from app.motion.bvh import Joint, Motion, parse_bvh, read_bvh, write_bvh
from app.motion.render import MotionRenderer, RenderConfig, _clip_segments
from app.motion.skeleton import forward_kinematics, map_key_joints
from tests.utils.media import probe


def top_level_boxes(path: Path) -> list[str]:
    """MP4 box types at the top level, in file order."""
    data = path.read_bytes()
    boxes, offset = [], 0
    while offset + 8 <= len(data):
        size = int.from_bytes(data[offset : offset + 4], "big")
        boxes.append(data[offset + 4 : offset + 8].decode("latin-1"))
        if size == 1:
            size = int.from_bytes(data[offset + 8 : offset + 16], "big")
        if size < 8:
            break
        offset += size
    return boxes


def orange_mask(frame: np.ndarray) -> np.ndarray:
    """Pixels of the right-side limbs (orange), which nothing else in the scene resembles."""
    rgb = frame[..., :3].astype(np.int32)
    return (rgb[..., 0] - rgb[..., 2] > 50) & (rgb[..., 0] > 60)


def figure_mask(frame: np.ndarray) -> np.ndarray:
    rgb = frame[..., :3].astype(np.int32)
    blue = rgb[..., 2] - rgb[..., 0] > 60
    return orange_mask(frame) | blue


def with_z_up_root(motion: Motion) -> Motion:
    """The same motion under a new root turned +90 degrees about X: Y-up becomes Z-up."""
    world = Joint("World", -1, np.zeros(3), ("Zrotation", "Yrotation", "Xrotation"))
    joints = [world] + [
        Joint(j.name, j.parent + 1, j.offset, j.channels, j.is_end_site) for j in motion.joints
    ]
    turn = np.tile([0.0, 0.0, 90.0], (motion.n_frames, 1))
    frames = np.concatenate([turn, motion.frames], axis=1)
    offsets = tuple(np.cumsum([0] + [len(j.channels) for j in joints[:-1]]).tolist())
    return Motion(tuple(joints), motion.frame_time, frames, offsets)


def test_render_keeps_every_frame_of_a_60_fps_clip_by_default(rng):
    motion = make_motion("wave", rng=rng, fps=60.0, duration_s=2.0)
    renderer = MotionRenderer(motion)
    assert renderer.fps == 60.0
    assert renderer.n_frames == motion.n_frames == len(list(renderer.frames()))


def test_render_frames_at_capped_fps(rng):
    motion = make_motion("wave", rng=rng, fps=60.0, duration_s=2.0)
    renderer = MotionRenderer(motion, RenderConfig(max_fps=30.0))
    frames = list(renderer.frames())
    assert renderer.fps == 30.0
    assert len(frames) == renderer.n_frames == 60  # times 0, 1/30, ..., 59/30 within 119/60 s
    assert frames[0].shape == (360, 640, 3) and frames[0].dtype == np.uint8
    padded = next(renderer.frames(pixel_format="rgb0"))
    assert padded.shape == (360, 640, 4)
    np.testing.assert_array_equal(padded[..., :3], frames[0])


def test_render_yuv420p_frames_are_the_rgb_frames_in_bt601(rng):
    # Drawn in Y'CbCr colours, the planes are the RGB frame as ffmpeg would convert it
    # (BT.601 limited range), up to rounding: the video looks as before, without ffmpeg's
    # conversion.
    renderer = MotionRenderer(make_motion("kick", rng=rng, duration_s=1.0))
    rgb = renderer.frame(15).astype(np.float64)
    planes = next(renderer.frames(15, 16, pixel_format="yuv420p"))
    assert planes.shape == (540, 640) and planes.dtype == np.uint8
    y = 16 + rgb @ np.array([65.481, 128.553, 24.966]) / 255
    cb = 128 + rgb[1::2, 1::2] @ np.array([-37.797, -74.203, 112.0]) / 255
    cr = 128 + rgb[1::2, 1::2] @ np.array([112.0, -93.786, -18.214]) / 255
    chroma = planes[360:].reshape(2, 180, 320).astype(np.float64)
    assert np.abs(planes[:360] - y).max() <= 1.0
    assert np.abs(chroma[0] - cb).max() <= 1.0
    assert np.abs(chroma[1] - cr).max() <= 1.0


@pytest.mark.parametrize("frame_time", ["0.0333333", "0.033333", "0.04"])
def test_write_clip_media_keeps_every_frame_of_the_bvh(rng, tmp_path, frame_time):
    # 90 frames in, 90 out: the BVH's rounded frame time must not cost the last frame.
    text = write_bvh(make_motion("wave", rng=rng, fps=30.0, duration_s=3.0), precision=6)
    text = re.sub(r"Frame Time:\s*\S+", f"Frame Time: {frame_time}", text)
    motion = parse_bvh(text.encode())
    assert motion.n_frames == 90
    result = media.write_clip_media(motion=motion, media_dir=tmp_path, clip_id=1)
    assert result.n_frames == 90
    import imageio_ffmpeg

    n_frames, _seconds = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / result.video_path))
    assert n_frames == 90


def test_render_z_up_clip_like_y_up(rng):
    motion = make_motion("kick", rng=rng, duration_s=1.5)
    z_up = with_z_up_root(motion)
    a = MotionRenderer(motion)
    b = MotionRenderer(z_up)
    np.testing.assert_allclose(b.up, [0.0, 0.0, 1.0])
    fa, fb = a.frame(20).astype(int), b.frame(20).astype(int)
    # Same pictures up to rounding at a few polygon edges.
    assert np.mean(np.any(fa != fb, axis=-1)) < 0.002
    assert figure_mask(fa.astype(np.uint8)).sum() > 2000


def test_render_camera_follows_walker(rng):
    motion = make_motion("walk", rng=rng, duration_s=8.0)
    key = map_key_joints(motion.joint_names)
    pelvis, _ = forward_kinematics(motion, joints=[key["pelvis"]])
    travel = np.linalg.norm(pelvis[-1, 0, [0, 2]] - pelvis[0, 0, [0, 2]])
    renderer = MotionRenderer(motion)
    assert travel > 2.0 * renderer.body_scale  # several metres: a fixed camera would lose it
    first, last = renderer.frame(0), renderer.frame(renderer.n_frames - 1)
    for frame in (first, last):
        ys, xs = np.nonzero(figure_mask(frame))
        assert len(xs) > 2000
        assert 0.3 * 640 < xs.mean() < 0.7 * 640
        assert 0.2 * 360 < ys.mean() < 0.8 * 360
    # The floor moved under the figure: the grid differs where the figure is not.
    background = ~(figure_mask(first) | figure_mask(last))
    assert np.mean(np.any(first != last, axis=-1)[background]) > 0.01


def test_render_shades_limbs(rng):
    renderer = MotionRenderer(make_motion("squat", rng=rng, duration_s=2.0))
    frame = renderer.frame(0)
    colours = {tuple(c) for c in frame[orange_mask(frame)]}
    assert len(colours) >= 3  # Lambert bands and the outline, not one flat colour
    brightness = frame[orange_mask(frame)].astype(int).sum(axis=1)
    assert brightness.max() - brightness.min() > 150


def test_poster_index_picks_kick_apex(rng):
    motion = make_motion("kick", rng=rng, duration_s=3.0)
    renderer = MotionRenderer(motion)
    key = map_key_joints(motion.joint_names)
    ankles, _ = forward_kinematics(motion, joints=[key["l_ankle"], key["r_ankle"]])
    height = ankles[:, :, 1].max(axis=1)  # Y-up clip, same frame rate as the rendering
    index = renderer.poster_index()
    assert height[index] > np.median(height) + 0.5 * (height.max() - np.median(height))


def test_clip_segments_to_the_image():
    # A 640x360 image, kept from -1 to 640 and 360: hand-worked crossings.
    xy0 = np.array([[100.0, 100.0], [-320.0, 180.0], [100.0, -50.0], [700.0, 10.0], [5.0, 5.0]])
    xy1 = np.array([[200.0, 150.0], [960.0, 180.0], [100.0, 5000.0], [900.0, 20.0], [5.0, 5.0]])
    start, end, inside = _clip_segments(xy0, xy1, 640, 360)
    assert inside.tolist() == [True, True, True, False, True]
    np.testing.assert_allclose(start[:3], [[100.0, 100.0], [-1.0, 180.0], [100.0, -1.0]])
    np.testing.assert_allclose(end[:3], [[200.0, 150.0], [640.0, 180.0], [100.0, 360.0]])
    np.testing.assert_allclose([start[4], end[4]], [[5.0, 5.0], [5.0, 5.0]])


def test_render_config_rejects_odd_size():
    with pytest.raises(ValueError, match="even"):
        RenderConfig(width=641)


def test_render_rejects_unmappable_rig():
    joint = Joint("Blob", -1, np.zeros(3), ("Xposition", "Yposition", "Zposition"))
    motion = Motion((joint,), 1 / 30, np.zeros((3, 3)), (0,))
    with pytest.raises(ValueError, match="pelvis"):
        MotionRenderer(motion)


@pytest.mark.shared_data
def test_write_clip_media_bandai_clip(shared_data, tmp_path):
    motion = read_bvh(shared_data / "bandai-1" / "dataset-1_bow_active_001.bvh")
    result = media.write_clip_media(motion=motion, media_dir=tmp_path, clip_id=7)
    video = tmp_path / result.video_path
    assert result.video_path == "videos/7.mp4" and result.poster_path == "posters/7.png"
    info = probe(video)
    assert str(info["video"]).startswith("h264")
    assert "yuv420p" in str(info["video"])
    assert info["size"] == (640, 360)
    assert info["frames"] == result.n_frames == motion.n_frames  # every BVH frame, no fewer
    boxes = top_level_boxes(video)
    assert boxes.index("moov") < boxes.index("mdat")  # +faststart: playable while loading
    with Image.open(tmp_path / result.poster_path) as poster:
        assert poster.format == "PNG" and poster.size == (640, 360)
        assert figure_mask(np.asarray(poster.convert("RGB"))).sum() > 2000
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["7.mp4", "7.png"]


@pytest.mark.shared_data
def test_write_clip_media_cmu_clip_at_its_own_60_fps(shared_data, tmp_path):
    # The video has exactly the BVH's frames: stepping a frame on the segment page is one
    # motion-capture frame, at any recording rate.
    motion = read_bvh(shared_data / "cmu" / "002_01.bvh")
    result = media.write_clip_media(motion=motion, media_dir=tmp_path, clip_id=1)
    info = probe(tmp_path / result.video_path)
    assert re.search(r"\b60 fps\b", str(info["video"]))
    assert info["frames"] == result.n_frames == motion.n_frames


def test_write_clip_media_failure_keeps_old_files(rng, tmp_path):
    motion = make_motion("jump", rng=rng, duration_s=1.0)
    first = media.write_clip_media(motion=motion, media_dir=tmp_path, clip_id=3)
    before = (tmp_path / first.video_path).read_bytes()
    with pytest.raises(media.EncodeError, match="ffmpeg exited"):
        media.write_clip_media(
            motion=motion,
            media_dir=tmp_path,
            clip_id=3,
            options=media.EncodeOptions(preset="no-such-preset"),
        )
    assert (tmp_path / first.video_path).read_bytes() == before
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["3.mp4", "3.png"]


def test_write_clip_media_removes_stale_temporaries(rng, tmp_path):
    stale = tmp_path / "videos" / ".tmp-5-abc.mp4"
    other = tmp_path / "videos" / ".tmp-50-abc.mp4"  # another clip's render, still running
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"half a video")
    other.write_bytes(b"half a video")
    media.write_clip_media(
        motion=make_motion("bow", rng=rng, duration_s=1.0), media_dir=tmp_path, clip_id=5
    )
    assert not stale.exists() and other.exists()
