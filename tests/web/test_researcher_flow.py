"""One researcher's whole day in Chromium, with a real worker rendering and training:
upload a clip, wait for its video, mark a segment by keys and one by dragging, link the crowd's
sentences, train, and read the metrics chart."""

from __future__ import annotations

import threading

from playwright.sync_api import expect
from sqlalchemy import select

from app.annotation.models import Segment
from app.motion.bvh import write_bvh
from tests.utils import add_annotation, make_user
from tests.utils.browser import CURVE_Y, canvas_y, frame_x, shoot, sign_in, wait_for_js, wait_saved
from tests.utils.motion import walk_then_squat
from tests.utils.training import build_training_data

TIMEOUT_MS = 60_000


def test_researcher_uploads_segments_links_trains_and_sees_metrics(
    live_server, page, app, session_factory
):
    from worker.main import Worker

    settings = app.state.settings
    researcher, _ = make_user(session_factory, "researcher", name="rex")
    annotator, _ = make_user(session_factory, "annotator", name="ann")
    build_training_data(session_factory, settings.media_dir, annotator.id)
    worker = Worker(session_factory=session_factory, settings=settings, worker_id="flow-worker")
    worker_thread = threading.Thread(target=worker.run, daemon=True)
    worker_thread.start()
    try:
        motion, _junction = walk_then_squat(4)
        data = write_bvh(motion, precision=6).encode()
        sign_in(page, live_server, "rex")

        # 1. Upload on the clips page; the worker renders it and the card turns "ready".
        page.goto(f"{live_server}/clips")
        page.set_input_files(
            "#upload-files",
            [{"name": "walk-squat.bvh", "mimeType": "text/plain", "buffer": data}],
        )
        page.wait_for_selector('.upload-item[data-state="uploaded"]', timeout=TIMEOUT_MS)
        card = page.locator(".clip-card", has_text="walk-squat.bvh")
        clip_id = int(card.get_attribute("data-clip-id"))
        card.locator('[data-role="status"]:text("ready")').wait_for(timeout=TIMEOUT_MS)
        first = add_annotation(
            session_factory, clip_id, annotator.id, "a person walks forward", 1.0
        )
        second = add_annotation(session_factory, clip_id, annotator.id, "a person squats down", 5.0)

        # 2. The segment page plays the rendered video.
        page.goto(f"{live_server}/clips/{clip_id}/segment")
        page.wait_for_selector("#timeline[data-loaded=true]")
        wait_for_js(page, "document.getElementById('video')?.readyState >= 1")
        n = int(page.locator("#timeline").get_attribute("data-frames") or motion.n_frames)

        # 3. A segment by keys: [ at frame 0, two 1 s hops, ] and Enter; link the first sentence.
        page.locator("#timeline").focus()
        page.keyboard.press("Home")
        page.keyboard.press("[")
        page.keyboard.press("Shift+.")
        page.keyboard.press("Shift+.")
        page.keyboard.press("]")
        page.keyboard.press("Enter")
        wait_saved(page, "frames 0–60")
        page.click(f'.sentence-item[data-annotation-id="{first}"] .sentence-toggle')
        page.wait_for_selector(
            f'.sentence-item[data-annotation-id="{first}"] .sentence-toggle[aria-pressed="true"]'
        )

        # 4. A segment by dragging over the squat; link the second sentence to it.
        page.keyboard.press("Escape")
        page.mouse.move(frame_x(page, 130, n), canvas_y(page, CURVE_Y))
        page.mouse.down()
        page.mouse.move(frame_x(page, 170, n), canvas_y(page, CURVE_Y), steps=4)
        page.mouse.move(frame_x(page, 200, n), canvas_y(page, CURVE_Y), steps=4)
        page.mouse.up()
        page.click("#save-segment")
        page.wait_for_selector(".segment-item.selected")
        wait_for_js(page, "document.getElementById('save-state').textContent.includes('Saved')")
        page.click(f'.sentence-item[data-annotation-id="{second}"] .sentence-toggle')
        page.wait_for_selector(
            f'.sentence-item[data-annotation-id="{second}"] .sentence-toggle[aria-pressed="true"]'
        )
        with session_factory() as session:
            segments = session.scalars(
                select(Segment).where(Segment.clip_id == clip_id).order_by(Segment.id)
            ).all()
            assert [(s.start_frame, s.end_frame) for s in segments][0] == (0, 60)
            assert [sorted(a.id for a in s.annotations) for s in segments] == [[first], [second]]
            assert 120 <= segments[1].start_frame < segments[1].end_frame <= n

        # 5. Train on the models page; the worker runs it; the metrics chart appears.
        page.goto(f"{live_server}/models")
        page.keyboard.press("t")
        expect(page.locator("#run-progress")).to_be_visible()
        run = page.locator(".run").first
        run.locator(".badge:text('succeeded')").wait_for(timeout=TIMEOUT_MS)
        chart = run.locator("svg.chart").first
        chart.wait_for(timeout=TIMEOUT_MS)
        assert chart.locator("rect").count() >= 5
        expect(page.locator("#models-table")).to_contain_text("active")
        shoot(page, "researcher-flow-models")
    finally:
        worker.request_stop(abandon=True)
        worker_thread.join(timeout=30)
