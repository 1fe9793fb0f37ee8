"""Under a proxy's sub-path: a real ``motionscribe serve --root-path /ms`` behind a reverse proxy
that serves it at ``/ms/`` and strips the prefix (as nginx's ``location /ms/ { proxy_pass
http://app/; }``). Chromium signs in, follows every link of the navigation, saves a sentence,
describes a library clip and signs out; every request the pages made must have gone under
``/ms/`` (the proxy answers anything else with 404) and none may have failed.

The proxy is a small ASGI app forwarding with httpx, run by uvicorn on a free port; it leaves
``Location`` headers alone, so a redirect without the prefix shows up as a 404 too.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest
from playwright.sync_api import expect
from sqlalchemy import select

from app.annotation.models import Annotation, Segment
from app.clips import service as clip_service
from app.demo.synthetic import make_clip
from app.users.models import User
from tests.utils import free_port

pytestmark = pytest.mark.slow

PREFIX = "/ms"
PASSWORD = "correct horse battery"
HOP_BY_HOP = {b"connection", b"keep-alive", b"transfer-encoding", b"upgrade", b"te", b"trailer"}


class PrefixProxy:
    """Forward ``<prefix>/...`` to ``upstream/...``; answer everything else 404 (and note it)."""

    def __init__(self, upstream: str, prefix: str) -> None:
        self.upstream = upstream
        self.prefix = prefix.encode()
        self.refused: list[str] = []

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        assert scope["type"] == "http"
        raw_path: bytes = scope.get("raw_path") or scope["path"].encode()
        if not raw_path.startswith(self.prefix + b"/"):
            self.refused.append(raw_path.decode("latin-1"))
            await send({"type": "http.response.start", "status": 404, "headers": []})
            await send({"type": "http.response.body", "body": b"not under the prefix"})
            return
        body = b""
        more = True
        while more:
            message = await receive()
            body += message.get("body", b"")
            more = message.get("more_body", False)
        target = raw_path[len(self.prefix) :].decode("latin-1")
        if scope["query_string"]:
            target += "?" + scope["query_string"].decode("latin-1")
        # Host stays the browser's (the sign-in's Origin check compares with it).
        headers = [(k, v) for k, v in scope["headers"] if k.lower() not in HOP_BY_HOP]
        async with httpx.AsyncClient(timeout=60) as client:
            request = client.build_request(
                scope["method"], self.upstream + target, headers=headers, content=body
            )
            response = await client.send(request, stream=True)
            try:
                await send(
                    {
                        "type": "http.response.start",
                        "status": response.status_code,
                        "headers": [
                            (k, v) for k, v in response.headers.raw if k.lower() not in HOP_BY_HOP
                        ],
                    }
                )
                async for chunk in response.aiter_raw():
                    await send({"type": "http.response.body", "body": chunk, "more_body": True})
                await send({"type": "http.response.body", "body": b""})
            finally:
                await response.aclose()


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.pop("DATABASE_URL", None)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2])
    return env


def _cli(*args: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", *args], env=_env(), capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr


def _seed(data_dir: Path, media: Path) -> int:
    """Users, a rendered clip with a segment and a sentence, through the services; the clip id."""
    from app.config import Settings
    from app.main import close_app, create_app

    for name, role in (("ada", "admin"), ("ann", "annotator")):
        _cli("users", "create", name, "--role", role, "--password", PASSWORD,
             "--data-dir", str(data_dir))  # fmt: skip
    settings = Settings(data_dir=data_dir, database_url="", allowed_hosts=["*"])
    app = create_app(settings, migrate=False)
    try:
        with app.state.session_factory() as session:
            ada = session.scalars(select(User).where(User.name == "ada")).one()
            clip, _ = clip_service.create_from_upload(
                session=session,
                media_dir=settings.media_dir,
                filename="walk.bvh",
                data=make_clip("walk", rng=np.random.default_rng(3), duration_s=4.0).encode(),
                uploaded_by=None,
            )
            (settings.media_dir / "renders").mkdir(parents=True, exist_ok=True)
            video, poster = f"renders/{clip.id}.mp4", f"renders/{clip.id}.png"
            shutil.copy(media / "clip.mp4", settings.media_dir / video)
            shutil.copy(media / "poster.png", settings.media_dir / poster)
            clip.video_path, clip.poster_path, clip.render_status = video, poster, "ready"
            annotation = Annotation(
                clip_id=clip.id, annotator_id=ada.id, time_s=1.0, subject="a person",
                sentence="a person walks forward slowly",
            )  # fmt: skip
            session.add(Segment(clip_id=clip.id, start_frame=0, end_frame=clip.n_frames,
                                annotations=[annotation]))  # fmt: skip
            session.commit()
            return int(clip.id)
    finally:
        close_app(app)


def _serve(data_dir: Path) -> tuple[subprocess.Popen[str], str]:
    server = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--data-dir", str(data_dir), "--port", "0",
         "--no-worker", "--root-path", PREFIX],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    assert server.stdout is not None
    deadline = time.monotonic() + 60
    for line in server.stdout:
        found = re.search(r"listening on (http://\S+)", line)
        if found:
            base = found.group(1)
            break
        assert time.monotonic() < deadline
    else:
        raise AssertionError("serve exited before listening")
    # Drain the access log, so the server never blocks on a full pipe.
    threading.Thread(target=server.stdout.read, daemon=True).start()
    while True:
        try:
            if httpx.get(f"{base}/readyz", timeout=5).status_code == 200:
                return server, base
        except httpx.HTTPError:
            pass
        assert server.poll() is None and time.monotonic() < deadline
        time.sleep(0.2)


@pytest.fixture()
def behind_proxy(tmp_path, media) -> Iterator[tuple[str, PrefixProxy, int]]:
    """(the proxy's URL of the app, e.g. http://127.0.0.1:PORT/ms, the proxy, the clip id)."""
    import uvicorn

    data_dir = tmp_path / "data"
    clip_id = _seed(data_dir, media)
    server, upstream = _serve(data_dir)
    proxy = PrefixProxy(upstream, PREFIX)
    port = free_port()
    front = uvicorn.Server(
        uvicorn.Config(proxy, host="127.0.0.1", port=port, log_level="warning", lifespan="off")
    )
    thread = threading.Thread(target=front.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not front.started:
        assert time.monotonic() < deadline, "proxy did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}{PREFIX}", proxy, clip_id
    finally:
        front.should_exit = True
        thread.join(timeout=10)
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()


def _sign_in_here(page: Any, name: str) -> None:
    """Fill in the sign-in form the page shows and send it."""
    page.fill("#name", name)
    page.fill("#password", PASSWORD)
    with page.expect_navigation():
        page.keyboard.press("Enter")


NAV = ["Annotate", "Clips", "Models", "Review", "Describe", "Admin"]


def test_every_page_link_form_redirect_and_fetch_stays_under_the_prefix(
    behind_proxy, browser
) -> None:
    base, proxy, clip_id = behind_proxy
    origin = base.removesuffix(PREFIX)
    context = browser.new_context(viewport={"width": 1366, "height": 768})
    page = context.new_page()
    requests: list[str] = []
    failed: list[str] = []
    page.on("request", lambda r: requests.append(f"{r.method} {r.url}"))
    page.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
    # ERR_ABORTED is a request the page dropped by navigating on (a poster still loading).
    page.on(
        "requestfailed",
        lambda r: (
            None if "ERR_ABORTED" in (r.failure or "") else failed.append(f"{r.url} {r.failure}")
        ),
    )
    page.on("pageerror", lambda e: failed.append(f"error {e}"))
    try:
        # Signed out, a page sends to sign-in under the prefix and back to itself after.
        page.goto(f"{base}/clips")
        assert urlsplit(page.url).path == f"{PREFIX}/login"
        assert urlsplit(page.url).query == f"next={PREFIX}/clips"
        _sign_in_here(page, "ada")
        assert urlsplit(page.url).path == f"{PREFIX}/clips"
        expect(page.locator(".clip-card").first).to_be_visible()

        # Every page of the navigation, from the links themselves.
        page.goto(f"{base}/")
        for label in NAV:
            with page.expect_navigation():
                page.locator("nav[aria-label=Main]").get_by_role("link", name=label).click()
            page.wait_for_load_state("networkidle")
            assert urlsplit(page.url).path == f"{PREFIX}/{label.lower()}", page.url
        page.locator("a.brand").click()
        page.wait_for_load_state("networkidle")
        assert urlsplit(page.url).path == f"{PREFIX}/"

        # The clips grid's links (poster, video, segment page) and the segment page's fetches.
        page.locator("nav[aria-label=Main]").get_by_role("link", name="Clips").click()
        with page.expect_navigation():
            page.locator(".clip-card a.button-link", has_text="Segment").first.click()
        assert urlsplit(page.url).path == f"{PREFIX}/clips/{clip_id}/segment"
        expect(page.locator("#video")).to_be_visible()
        page.wait_for_load_state("networkidle")
        with page.expect_navigation():
            page.get_by_role("link", name="Clips", exact=True).first.click()

        # Describe a library clip: the page fetches its BVH, then posts it (no model yet: 409,
        # the page says so and links to the models page under the prefix).
        page.goto(f"{base}/describe")
        page.check('input[name="source"][value="library"]')
        page.select_option("#describe-clip", value=str(clip_id))
        page.click("#describe-submit")
        expect(page.locator("#no-model")).to_be_visible()
        expect(page.locator("#no-model a")).to_have_attribute("href", f"{PREFIX}/models")
        failed.remove(f"409 {base}/api/v1/describe")
        page.goto(f"{base}/admin")
        expect(page.locator("#export-csv")).to_have_attribute(
            "href", f"{PREFIX}/api/v1/export/dataset.csv"
        )
        with page.expect_download() as download:
            page.locator("#export-csv").click()
        assert "walks forward slowly" in Path(download.value.path()).read_text()

        # Sign out (a form post, a redirect), then an annotator saves a sentence.
        with page.expect_navigation():
            page.locator("form.signout button").click()
        assert urlsplit(page.url).path == f"{PREFIX}/login"
        page.goto(f"{base}/login")
        _sign_in_here(page, "ann")
        assert urlsplit(page.url).path == f"{PREFIX}/"
        page.goto(f"{base}/annotate")
        expect(page.locator("#annotate")).to_have_attribute("data-busy", "false")
        expect(page.locator("#video")).to_be_visible()
        sentence = "the person walks ahead with calm steps"
        page.locator("#sentence").fill(sentence)
        page.keyboard.press("Enter")
        expect(page.locator("#save-status")).to_contain_text(f"Saved: “{sentence}”")
        page.wait_for_load_state("networkidle")
        # Swagger UI, too, loads its files and the OpenAPI document under the prefix.
        page.goto(f"{base}/docs")
        expect(page.locator(".swagger-ui .info")).to_be_visible()
        page.wait_for_load_state("networkidle")
    finally:
        context.close()

    assert proxy.refused == [], f"requests outside {PREFIX}/: {proxy.refused}"
    assert failed == [], failed
    outside = [r for r in requests if not r.split(" ", 1)[1].startswith(f"{origin}{PREFIX}/")]
    assert outside == [], f"requests outside {PREFIX}/: {outside}"
    # Each kind of request was seen: pages, a form post, API reads and writes, media, static.
    seen = "\n".join(requests)
    for expected in (
        f"GET {base}/clips/{clip_id}/segment",
        f"POST {base}/login",
        f"POST {base}/logout",
        f"GET {base}/api/v1/clips/{clip_id}/bvh",
        f"POST {base}/api/v1/describe",
        f"POST {base}/api/v1/clips/{clip_id}/annotations",
        f"GET {base}/api/v1/clips/{clip_id}/video",
        f"GET {base}/static/js/url.js",
        f"GET {base}/openapi.json",
    ):
        assert expected in seen, (expected, requests)
