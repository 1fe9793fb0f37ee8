"""A clip's media files: the rendered MP4 and its poster, written atomically under media_dir.

Paths stored on the clip are relative to the media directory: ``videos/{clip_id}.mp4`` and
``posters/{clip_id}.png``. Files are written to a hidden temporary name beside their target and
renamed into place, so a reader sees the old file or the complete new one, and a failed render
leaves nothing behind. Temporaries of a worker killed mid-render are removed by the next render
of the same clip.
"""

from __future__ import annotations

import logging
import os
import subprocess
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from app.motion.bvh import Motion
from app.motion.render import MotionRenderer, RenderConfig

log = logging.getLogger(__name__)

VIDEO_DIR = "videos"
POSTER_DIR = "posters"
POSTER_SUPERSAMPLE = 2  # the poster is one still frame: antialias it (4 samples a pixel)
_TMP_PREFIX = ".tmp-"


class EncodeError(RuntimeError):
    """ffmpeg failed; the message carries the end of its error output."""


@dataclass(frozen=True)
class RenderedMedia:
    """What :func:`write_clip_media` wrote (paths relative to the media directory)."""

    video_path: str
    poster_path: str
    n_frames: int
    fps: float
    seconds: float  # wall time of the render, encoding included


@dataclass(frozen=True)
class EncodeOptions:
    """libx264 settings. ``threads=None`` lets ffmpeg choose (one per core).

    The defaults are chosen for speed (bench/bench_render.py, docs/performance.md): ``ultrafast``
    encodes in about a third of ``veryfast``'s CPU time at three times the bitrate; B-frames
    cost nothing measurable and save ~12 %. ``sws_flags`` applies to RGB input only: nearest-
    neighbour chroma subsampling saved ~10 % of the encode on flat-shaded frames. The worker's
    renders hand ffmpeg yuv420p planes, which it encodes without a conversion.
    """

    crf: int = 23
    preset: str = "ultrafast"
    x264_params: str = "bframes=3:b-adapt=0"
    sws_flags: str = "neighbor"
    threads: int | None = None


def video_path(clip_id: int) -> str:
    return f"{VIDEO_DIR}/{clip_id}.mp4"


def poster_path(clip_id: int) -> str:
    return f"{POSTER_DIR}/{clip_id}.png"


def ffmpeg_exe() -> str:
    import imageio_ffmpeg  # type: ignore[import-untyped]

    return str(imageio_ffmpeg.get_ffmpeg_exe())


def encode_mp4(
    frames: Iterable[NDArray[np.uint8]],
    path: Path,
    *,
    width: int,
    height: int,
    fps: float,
    pixel_format: str = "rgb24",
    options: EncodeOptions | None = None,
) -> int:
    """Pipe raw frames to ffmpeg: H.264 (libx264), yuv420p, ``+faststart`` MP4 at ``path``.

    yuv420p and the moov atom at the front are what browsers need to start playing an MP4
    before it has fully downloaded.

    Parameters
    ----------
    frames : iterable of array, uint8
        In ``pixel_format`` layout: ``rgb24`` (height, width, 3), ``rgb0`` (height, width, 4),
        or ``yuv420p`` (height * 3 // 2, width), the planes the encoder takes, which spares
        ffmpeg its colour conversion.
    path : Path
        Output file (written by ffmpeg directly; callers wanting atomicity pass a temporary).

    Returns
    -------
    int
        Number of frames written.

    Raises
    ------
    EncodeError
        If ffmpeg exits with an error or a frame has the wrong shape.
    """
    opts = options or EncodeOptions()
    shape = {
        "rgb24": (height, width, 3),
        "rgb0": (height, width, 4),
        "yuv420p": (height * 3 // 2, width),
    }[pixel_format]
    command = [
        ffmpeg_exe(),
        "-hide_banner",
        "-loglevel",
        "error",
        "-y",
        "-f",
        "rawvideo",
        "-pix_fmt",
        pixel_format,
        "-s",
        f"{width}x{height}",
        "-framerate",
        f"{fps:.6g}",
        "-i",
        "pipe:0",
        "-an",
        "-sws_flags",
        opts.sws_flags,
        "-c:v",
        "libx264",
        "-preset",
        opts.preset,
        "-crf",
        str(opts.crf),
        "-pix_fmt",
        "yuv420p",
        "-movflags",
        "+faststart",
    ]
    if opts.x264_params:
        command += ["-x264-params", opts.x264_params]
    if opts.threads is not None:
        command += ["-threads", str(opts.threads)]
    command += ["-f", "mp4", str(path)]
    n = 0
    with tempfile.TemporaryFile() as errors:
        process = subprocess.Popen(command, stdin=subprocess.PIPE, stderr=errors)
        stdin = process.stdin
        if stdin is None:  # cannot happen with stdin=PIPE; keeps the type checker honest
            raise EncodeError("ffmpeg has no input pipe")
        try:
            for frame in frames:
                if frame.shape != shape or frame.dtype != np.uint8:
                    raise EncodeError(
                        f"frame {n} has shape {frame.shape} {frame.dtype}, expected {shape} uint8"
                    )
                stdin.write(np.ascontiguousarray(frame).data)  # no copy when contiguous
                n += 1
            stdin.close()
        except BrokenPipeError:
            pass  # ffmpeg died; its exit code and message are reported below
        except BaseException:
            process.kill()
            process.wait()
            raise
        finally:
            if not stdin.closed:
                try:
                    stdin.close()
                except BrokenPipeError:
                    pass
        code = process.wait()
        if code != 0:
            errors.seek(0)
            message = errors.read().decode("utf-8", "replace").strip()[-2000:]
            raise EncodeError(f"ffmpeg exited with code {code}: {message or '(no output)'}")
    if n == 0:
        raise EncodeError("no frames to encode")
    return n


def _temporary(target: Path, clip_id: int) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(
        dir=target.parent, prefix=f"{_TMP_PREFIX}{clip_id}-", suffix=target.suffix
    )
    os.fchmod(fd, 0o644)  # readable by a web server running as another user
    os.close(fd)
    return Path(name)


def remove_stale_temporaries(media_dir: Path, clip_id: int) -> int:
    """Delete temporaries left by an earlier, interrupted render of this clip; their count."""
    removed = 0
    for folder in (VIDEO_DIR, POSTER_DIR):
        for path in (media_dir / folder).glob(f"{_TMP_PREFIX}{clip_id}-*"):
            path.unlink(missing_ok=True)
            removed += 1
    if removed:
        log.info("removed %d stale temporary file(s) of clip %d", removed, clip_id)
    return removed


def encode_motion(
    renderer: MotionRenderer, path: Path, *, options: EncodeOptions | None = None
) -> int:
    """Encode every frame of the renderer's motion to an MP4 at ``path``, one video frame per
    motion frame at the motion's rate; the number of frames written."""
    cfg = renderer.config
    return encode_mp4(
        renderer.frames(pixel_format="yuv420p"),
        path,
        width=cfg.width,
        height=cfg.height,
        fps=renderer.fps,
        pixel_format="yuv420p",
        options=options,
    )


def write_clip_media(
    *,
    motion: Motion,
    media_dir: Path,
    clip_id: int,
    config: RenderConfig | None = None,
    options: EncodeOptions | None = None,
) -> RenderedMedia:
    """Render ``motion`` to ``videos/{clip_id}.mp4`` and ``posters/{clip_id}.png``.

    Both files are complete or absent: they are written to temporaries and renamed into place
    only once both exist; on any error the temporaries are removed and the exception raised.
    """
    started = time.perf_counter()
    renderer = MotionRenderer(motion, config)
    remove_stale_temporaries(media_dir, clip_id)
    video_target = media_dir / video_path(clip_id)
    poster_target = media_dir / poster_path(clip_id)
    video_tmp = _temporary(video_target, clip_id)
    poster_tmp = _temporary(poster_target, clip_id)
    try:
        n = encode_motion(renderer, video_tmp, options=options)
        poster = renderer.frame(renderer.poster_index(), supersample=POSTER_SUPERSAMPLE)
        Image.fromarray(poster, "RGB").save(poster_tmp, format="PNG")
        os.replace(video_tmp, video_target)
        os.replace(poster_tmp, poster_target)
    except BaseException:
        video_tmp.unlink(missing_ok=True)
        poster_tmp.unlink(missing_ok=True)
        raise
    return RenderedMedia(
        video_path=video_path(clip_id),
        poster_path=poster_path(clip_id),
        n_frames=n,
        fps=renderer.fps,
        seconds=time.perf_counter() - started,
    )


def remove_clip_media(media_dir: Path, clip_id: int) -> None:
    """Delete a clip's rendered files (if any) and any temporaries."""
    (media_dir / video_path(clip_id)).unlink(missing_ok=True)
    (media_dir / poster_path(clip_id)).unlink(missing_ok=True)
    remove_stale_temporaries(media_dir, clip_id)
