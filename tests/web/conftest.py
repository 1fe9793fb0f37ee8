"""Browser tests: a live server on a free localhost port and Debian's headless Chromium.

The fixtures (``live_server``, ``browser``, ``page``) live in tests/conftest.py, so the browser
attacks in tests/security share the one Chromium; the helpers that drive the pages (sign_in,
shoot, wait_for_js, ...) live in tests/utils/browser.py. Screenshots of every page land in
test-output/screenshots/ (or $MOTIONSCRIBE_TEST_OUTPUT) so a person can look at them after the run.
"""

from __future__ import annotations

import subprocess

import pytest

MEDIA_CLIP_S = 4.0
MEDIA_FPS = 30


@pytest.fixture(scope="session")
def media(tmp_path_factory):
    """A tiny H.264 MP4 and PNG poster (ffmpeg's test pattern), standing in for a rendered clip."""
    import imageio_ffmpeg

    folder = tmp_path_factory.mktemp("media")
    ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
    source = ["-f", "lavfi", "-i", f"testsrc=size=320x180:rate={MEDIA_FPS}:duration={MEDIA_CLIP_S}"]
    subprocess.run(
        [ffmpeg, "-loglevel", "error", "-y", *source, "-c:v", "libx264", "-pix_fmt", "yuv420p"]
        + ["-movflags", "+faststart", str(folder / "clip.mp4")],
        check=True,
    )
    subprocess.run(
        [ffmpeg, "-loglevel", "error", "-y", *source, "-frames:v", "1", str(folder / "poster.png")],
        check=True,
    )
    return folder
