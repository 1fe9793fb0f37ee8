"""Driving the pages in Chromium: signing in, screenshots, waiting under the pages' CSP, and
where on the segment page's timeline canvas a frame or band lies.

The fixtures (``live_server``, ``browser``, ``page``, ``media``) stay in the conftest files.
Screenshots land in test-output/screenshots/ (or $MOTIONSCRIBE_TEST_OUTPUT).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from tests.utils import REPO_ROOT

CHROMIUM = os.environ.get("MOTIONSCRIBE_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
]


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


# The segment page's timeline canvas (segment.js).
X0 = 8  # the timeline's left and right margin (segment.js)
CURVE_Y = 36  # inside the speed-curve band: a drag there starts a new segment


def frame_x(page, frame: int, n_frames: int) -> float:
    box = page.locator("#timeline").bounding_box()
    return box["x"] + X0 + frame / n_frames * (box["width"] - 2 * X0)


def canvas_y(page, y: float) -> float:
    return page.locator("#timeline").bounding_box()["y"] + y


def wait_saved(page, text: str) -> None:
    wait_for_js(
        page, "t => document.getElementById('save-state').textContent.includes(t)", arg=text
    )
