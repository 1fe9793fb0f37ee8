"""Browser tests: a live server on a free localhost port and Debian's headless Chromium.

The fixtures (``live_server``, ``browser``, ``page``) live in tests/conftest.py, so the browser
attacks in tests/security share the one Chromium. Screenshots of every page land in
test-output/screenshots/ (or $MOTIONSCRIBE_TEST_OUTPUT) so a person can look at them after the run.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

from tests.conftest import CHROMIUM, CHROMIUM_ARGS, REPO_ROOT

__all__ = ["CHROMIUM", "CHROMIUM_ARGS", "screenshot_dir", "shoot", "sign_in", "wait_for_js"]


def screenshot_dir() -> Path:
    root = Path(os.environ.get("MOTIONSCRIBE_TEST_OUTPUT", REPO_ROOT / "test-output"))
    path = root / "screenshots"
    path.mkdir(parents=True, exist_ok=True)
    return path


def sign_in(page, base_url: str, name: str, password: str = "correct horse battery") -> None:
    page.goto(f"{base_url}/login")
    page.fill("#name", name)
    page.fill("#password", password)
    with page.expect_navigation():
        page.keyboard.press("Enter")


def shoot(page, name: str) -> None:
    page.screenshot(path=str(screenshot_dir() / f"{name}.png"), full_page=True)


SCREEN_SIZES = {"1366x768": (1366, 768), "390x844": (390, 844)}


def shoot_sizes(page, name: str) -> None:
    """Screenshots at a laptop's 1366x768 and a phone's 390x844, then the size it had."""
    before = page.viewport_size
    for label, (width, height) in SCREEN_SIZES.items():
        page.set_viewport_size({"width": width, "height": height})
        page.wait_for_timeout(150)  # layout and canvases follow the resize
        page.screenshot(path=str(screenshot_dir() / f"{name}-{label}.png"), full_page=True)
    if before:
        page.set_viewport_size(before)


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


def wait_for_js(page, expression: str, arg=None, timeout: float = 30_000) -> None:
    """Wait until ``expression`` (a JS expression or function of ``arg``) is truthy.

    Playwright's ``wait_for_function`` compiles its predicate with eval inside the page, which
    the pages' Content-Security-Policy forbids; ``page.evaluate`` runs through the DevTools
    protocol instead, so this polls with it.
    """
    deadline = time.monotonic() + timeout / 1000
    while not page.evaluate(expression, arg):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout / 1000:g} s waiting for {expression}")
        page.wait_for_timeout(50)
