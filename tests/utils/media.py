"""What ffmpeg itself reads from a rendered video."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from app.clips import media


def probe(path: Path) -> dict[str, object]:
    """Codec line and decoded frame count of a video, read from ffmpeg itself."""
    exe = media.ffmpeg_exe()
    info = subprocess.run(
        [exe, "-hide_banner", "-i", str(path)], capture_output=True, text=True
    ).stderr
    stream = re.search(r"Stream #\S+.*?: Video: (.*)", info)
    assert stream is not None, info
    decoded = subprocess.run(
        [exe, "-hide_banner", "-nostats", "-i", str(path), "-f", "null", "-"],
        capture_output=True,
        text=True,
        check=True,
    ).stderr
    # "-f null" reports the frames it decoded: "frame=  125 fps=..." (last progress line).
    frames = re.findall(r"frame=\s*(\d+)", decoded)
    size = re.search(r"(\d{2,5})x(\d{2,5})", stream.group(1))
    assert size is not None
    return {
        "video": stream.group(1),
        "frames": int(frames[-1]) if frames else -1,
        "size": (int(size.group(1)), int(size.group(2))),
    }
