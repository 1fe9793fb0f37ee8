"""Render speed: clip seconds per render second, on one core, for the worker's render job.

Each clip goes through exactly what the worker runs (``app.clips.media.write_clip_media``:
forward kinematics, drawing, H.264 encoding by ffmpeg, the poster), with the whole process and
its ffmpeg child pinned to one CPU (``os.sched_setaffinity``), so "x real time" is the one-core
figure the target (>= 10x for a 30 fps clip) is about. CPU seconds (this process plus ffmpeg)
are reported too: they do not depend on what else runs on the machine. The baseline is real
time (1x): an annotator watching the clip as it renders.

    .venv/bin/python bench/bench_render.py [--repeats 3] [--all-cores] [--presets P1,P2]

Clips: two Bandai clips (30 fps) and a CMU clip (60 fps, every frame) from ../shared/data,
and synthetic clips of 20 s and 4 s (the target's "4 s clip in < 0.4 s"), which are all that is
left when the data folder is missing.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from app.clips.media import EncodeOptions, write_clip_media  # noqa: E402
from app.demo.synthetic import make_motion  # noqa: E402
from app.motion.bvh import Motion, read_bvh  # noqa: E402
from app.motion.render import MotionRenderer, RenderConfig  # noqa: E402

DATA = Path(os.environ.get("MOTIONSCRIBE_SHARED_DATA", REPO.parent / "shared" / "data"))


def clips() -> list[tuple[str, Motion]]:
    out: list[tuple[str, Motion]] = []
    bandai = DATA / "bandai-1" / "dataset-1_walk_normal_001.bvh"
    long_bandai = DATA / "bandai-1" / "dataset-1_dance-short_normal_001.bvh"
    cmu = DATA / "cmu" / "001_01.bvh"
    for label, path in (
        ("bandai walk", bandai),
        ("bandai dance", long_bandai),
        ("cmu 001_01", cmu),
    ):
        if path.exists():
            out.append((label, read_bvh(path)))
        else:
            print(f"(missing {path}; using a synthetic clip instead)")
    rng = np.random.default_rng(0)
    out.append(("synthetic walk", make_motion("walk", rng=rng, duration_s=20.0)))
    out.append(("synthetic kick", make_motion("kick", rng=rng, duration_s=4.0)))  # the 4 s target
    return out


def cpu_children() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def measure(motion: Motion, preset: str, repeats: int, media_dir: Path) -> dict[str, float]:
    best: dict[str, float] = {}
    for _ in range(repeats):
        wall0, self0, child0 = time.perf_counter(), time.process_time(), cpu_children()
        result = write_clip_media(
            motion=motion, media_dir=media_dir, clip_id=1, options=EncodeOptions(preset=preset)
        )
        wall = time.perf_counter() - wall0
        cpu_self = time.process_time() - self0
        cpu_ffmpeg = cpu_children() - child0
        if not best or wall < best["wall"]:
            best = {
                "wall": wall,
                "self": cpu_self,
                "ffmpeg": cpu_ffmpeg,
                "frames": result.n_frames,
                "bytes": (media_dir / result.video_path).stat().st_size,
            }
    return best


def draw_only(motion: Motion, repeats: int) -> float:
    """CPU seconds to draw every frame as yuv420p (no encoding), best of ``repeats``."""
    renderer = MotionRenderer(motion, RenderConfig())
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        for _frame in renderer.frames(pixel_format="yuv420p"):
            pass
        best = min(best, time.process_time() - start)
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--all-cores", action="store_true", help="do not pin to one CPU")
    parser.add_argument("--presets", default="ultrafast,veryfast")
    args = parser.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    if not args.all_cores:
        os.sched_setaffinity(0, {cpus[-1]})
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"{len(cpus)} cpus, pinned to {'all' if args.all_cores else f'cpu {cpus[-1]}'}, "
        f"load average {os.getloadavg()[0]:.2f} at start"
    )
    cfg = RenderConfig()
    cap = "the clip's own fps" if cfg.max_fps is None else f"<= {cfg.max_fps:g} fps"
    print(f"render {cfg.width}x{cfg.height}, {cap}, libx264 crf 23, yuv420p")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, motion in clips():
            draw = draw_only(motion, args.repeats)
            for preset in args.presets.split(","):
                m = measure(motion, preset, args.repeats, Path(tmp))
                cpu = m["self"] + m["ffmpeg"]
                rows.append(
                    (
                        label,
                        f"{motion.fps:.0f}",
                        f"{motion.duration_s:.1f}",
                        f"{m['frames']:.0f}",
                        preset,
                        f"{m['wall']:.2f}",
                        f"{motion.duration_s / m['wall']:.1f}x",
                        f"{1e3 * draw / m['frames']:.2f}",
                        f"{m['self']:.2f} + {m['ffmpeg']:.2f}",
                        f"{motion.duration_s / cpu:.1f}x",
                        f"{8 * m['bytes'] / motion.duration_s / 1e3:.0f}",
                    )
                )
    header = (
        "clip",
        "fps",
        "clip s",
        "frames",
        "x264 preset",
        "render s (wall)",
        "x real time (wall)",
        "draw ms/frame",
        "CPU s (self + ffmpeg)",
        "x real time (CPU)",
        "kbit/s",
    )
    print()
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" if i in (0, 4) else "---:" for i in range(len(header))) + "|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
