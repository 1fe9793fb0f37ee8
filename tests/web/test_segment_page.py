"""The segment page in Chromium: marking by keys and by dragging (with snapping), adjusting,
linking sentences by clicking, warnings, and what ends up in the database."""

from __future__ import annotations

from playwright.sync_api import expect
from sqlalchemy import select

from app.annotation.models import Segment
from app.clips import service as clip_service
from app.motion.bvh import write_bvh
from tests.utils import add_annotation, make_user
from tests.utils.browser import (
    CURVE_Y,
    canvas_y,
    frame_x,
    shoot,
    shoot_sizes,
    sign_in,
    wait_for_js,
    wait_saved,
)
from tests.utils.clips import render_clip
from tests.utils.motion import walk_then_squat

TIMEOUT_MS = 15_000
MARKER_Y = 22 + 30 + 8  # the sentence markers' band
LANE_Y = 22 + 30 + 16 + 10 + 9  # middle of the first segment lane


def add_walk_squat_clip(session_factory, media_dir) -> tuple[int, float, int]:
    motion, junction = walk_then_squat(4)
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=media_dir,
            filename="walk-then-squat.bvh",
            data=write_bvh(motion, precision=6).encode(),
            uploaded_by=None,
        )
        return clip.id, junction, clip.n_frames


def segments_in_db(session_factory, clip_id: int) -> list[tuple[int, int, list[int]]]:
    with session_factory() as session:
        rows = session.scalars(
            select(Segment).where(Segment.clip_id == clip_id).order_by(Segment.id)
        )
        return [(s.start_frame, s.end_frame, sorted(a.id for a in s.annotations)) for s in rows]


def test_segment_page_marks_by_keys_and_drag_links_sentences_and_warns(
    live_server, page, session_factory, settings
):
    make_user(session_factory, "researcher", name="rosa")
    annotator, _ = make_user(session_factory, "annotator", name="ada")
    clip_id, junction, n = add_walk_squat_clip(session_factory, settings.media_dir)
    has_video = render_clip(session_factory, settings.media_dir, clip_id)
    s1 = add_annotation(session_factory, clip_id, annotator.id, "a person walks forward", 1.0)
    s2 = add_annotation(session_factory, clip_id, annotator.id, "someone takes a few steps", 2.2)
    s3 = add_annotation(session_factory, clip_id, annotator.id, "<script>alert(1)</script>", 5.5)
    dialogs = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))

    sign_in(page, live_server, "rosa")
    page.goto(f"{live_server}/clips/{clip_id}/segment")
    page.wait_for_selector("#timeline[data-loaded=true]")
    if has_video:
        wait_for_js(page, "document.getElementById('video')?.readyState >= 1")
    assert page.locator(".sentence-item").count() == 3
    assert page.locator(
        f'.sentence-item[data-annotation-id="{s3}"] .sentence-text'
    ).inner_text() == ("<script>alert(1)</script>")
    boundaries = [
        int(f) for f in page.locator("#timeline").get_attribute("data-boundaries").split(",")
    ]
    assert any(abs(f / 30.0 - junction) <= 0.35 for f in boundaries), (boundaries, junction)

    # 1. By keys: start at frame 15, end 2 s + 3 frames later, Enter saves.
    page.locator("#timeline").focus()
    page.keyboard.press("Home")
    for _ in range(15):
        page.keyboard.press(".")
    page.keyboard.press("[")
    page.keyboard.press("Shift+.")
    page.keyboard.press("Shift+.")
    for _ in range(4):
        page.keyboard.press(".")
    page.keyboard.press(",")
    assert page.locator("#timeline").get_attribute("data-frame") == "78"
    assert "frame 78 / " in page.locator("#time-readout").inner_text()
    page.keyboard.press("]")
    assert page.input_value("#sel-start") == "15" and page.input_value("#sel-end") == "78"
    assert "not saved" in page.locator("#selection-state").inner_text()
    page.keyboard.press("Enter")
    wait_saved(page, "frames 15–78")
    page.wait_for_selector(".segment-item.selected")
    assert segments_in_db(session_factory, clip_id) == [(15, 78, [])]
    first_id = int(page.locator(".segment-item.selected").get_attribute("data-segment-id"))

    # 2. Link two sentences to it by clicking them; click one again to unlink, and re-link.
    for sid in (s1, s2):
        page.click(f'.sentence-item[data-annotation-id="{sid}"] .sentence-toggle')
        page.wait_for_selector(
            f'.sentence-item[data-annotation-id="{sid}"] .sentence-toggle[aria-pressed="true"]'
        )
    assert segments_in_db(session_factory, clip_id) == [(15, 78, sorted([s1, s2]))]
    page.click(f'.sentence-item[data-annotation-id="{s2}"] .sentence-toggle')
    page.wait_for_selector(
        f'.sentence-item[data-annotation-id="{s2}"] .sentence-toggle[aria-pressed="false"]'
    )
    assert segments_in_db(session_factory, clip_id) == [(15, 78, [s1])]
    page.click(f'.sentence-item[data-annotation-id="{s2}"] .sentence-toggle')
    page.wait_for_selector(
        f'.sentence-item[data-annotation-id="{s2}"] .sentence-toggle[aria-pressed="true"]'
    )

    # 3. By dragging on the timeline, ending a few pixels from a suggested boundary: it snaps.
    target = min(boundaries, key=lambda f: abs(f / 30.0 - junction))
    start = target - 45
    page.mouse.move(frame_x(page, start, n), canvas_y(page, CURVE_Y))
    page.mouse.down()
    page.mouse.move(frame_x(page, start + 20, n), canvas_y(page, CURVE_Y), steps=4)
    page.mouse.move(frame_x(page, target, n) + 4, canvas_y(page, CURVE_Y), steps=4)
    indicator = page.locator("#snap-indicator").inner_text()
    assert f"suggested boundary at frame {target}" in indicator, indicator
    page.mouse.up()
    assert page.input_value("#sel-end") == str(target)
    drag_start = int(page.input_value("#sel-start"))
    assert abs(drag_start - start) <= 1
    page.click("#save-segment")
    # It overlaps segment 1 (issue 19 bug 2: it used to save with a warning only): refused,
    # and saved only when the researcher says they mean it.
    expect(page.locator("#selection-error")).to_contain_text(
        f"frames {drag_start}-{target} overlap segment 1 (frames 15-78)"
    )
    assert len(segments_in_db(session_factory, clip_id)) == 1
    page.click("#save-overlapping")
    wait_saved(page, f"frames {drag_start}–{target}")
    second = (drag_start, target, [])
    assert segments_in_db(session_factory, clip_id) == [(15, 78, sorted([s1, s2])), second]

    # Overlap (segments 1 and 2 share frames 60..78 or so), empty and unlinked warnings.
    page.wait_for_selector('#warnings [data-warning="overlap"]')
    overlap = page.locator('#warnings [data-warning="overlap"]').inner_text()
    assert f"overlap by {78 - drag_start} frames" in overlap, overlap
    assert page.locator('#warnings [data-warning="empty"]').count() == 1
    assert (
        "1 sentence is not linked"
        in page.locator('#warnings [data-warning="unlinked"]').inner_text()
    )

    # 4. Drag the first segment's end handle back before the second starts: PATCH, exact frames.
    page.keyboard.press("Escape")
    page.click(f'.segment-item[data-segment-id="{first_id}"] .segment-select')
    handle_x = frame_x(page, 78, n)
    new_end = drag_start - 2
    page.mouse.move(handle_x, canvas_y(page, LANE_Y))
    page.mouse.down()
    page.mouse.move(frame_x(page, new_end, n), canvas_y(page, LANE_Y), steps=5)
    page.mouse.up()
    wait_saved(page, f"now frames 15–{new_end}")
    assert segments_in_db(session_factory, clip_id)[0] == (15, new_end, sorted([s1, s2]))
    wait_for_js(page, "!document.querySelector('#warnings [data-warning=overlap]')")
    shoot(page, "segment")
    assert dialogs == []


def test_segment_page_speed_loop_jump_and_edit(live_server, page, session_factory, settings):
    make_user(session_factory, "researcher", name="remy")
    clip_id, _, n = add_walk_squat_clip(session_factory, settings.media_dir)
    with session_factory() as session:
        session.add_all(
            [
                Segment(clip_id=clip_id, start_frame=10, end_frame=40),
                Segment(clip_id=clip_id, start_frame=60, end_frame=90),
            ]
        )
        session.commit()
    annotator, _ = make_user(session_factory, "annotator", name="ali")
    add_annotation(session_factory, clip_id, annotator.id, "a person <b>walks</b> on", 2.0)
    sign_in(page, live_server, "remy")
    page.goto(f"{live_server}/clips/{clip_id}/segment")
    page.wait_for_selector("#timeline[data-loaded=true]")
    # No video rendered: the page runs on its own clock and says so.
    assert page.locator("#video").count() == 0
    assert "No video yet (pending)" in page.locator("#no-video-text").inner_text()
    # A sentence marker's tooltip shows the sentence as text.
    page.mouse.move(frame_x(page, 60, n), canvas_y(page, MARKER_Y))
    assert page.locator("#timeline-tip").inner_text() == "2.00 s · ali: “a person <b>walks</b> on”"
    page.locator("#timeline").focus()
    # Speed: - and = walk through 0.25x .. 2x.
    page.keyboard.press("-")
    assert page.input_value("#speed") == "0.75"
    for _ in range(5):
        page.keyboard.press("=")
    assert page.input_value("#speed") == "2"
    # Jump: J next, K previous; the selected segment's start is the playhead.
    page.keyboard.press("j")
    assert page.locator("#timeline").get_attribute("data-frame") == "10"
    page.keyboard.press("PageDown")
    assert page.locator("#timeline").get_attribute("data-frame") == "60"
    page.keyboard.press("k")
    assert page.locator("#timeline").get_attribute("data-frame") == "10"
    # Loop inside the selected segment: playback wraps from its end back to its start.
    page.keyboard.press("l")
    assert page.is_checked("#loop")
    page.keyboard.press("Space")
    page.wait_for_timeout(1200)  # 30 frames at 2x take 0.5 s
    frame = int(page.locator("#timeline").get_attribute("data-frame"))
    page.keyboard.press("Space")
    assert 10 <= frame <= 40, frame
    # Edit bounds in the list, and move the end to the playhead with }.
    seg = page.locator(".segment-item").nth(1)
    seg.locator("text=Edit").click()
    seg.locator("input").nth(0).fill("55")
    seg.locator("input").nth(1).fill("95")
    seg.locator("input").nth(1).press("Enter")
    wait_saved(page, "now frames 55–95")
    assert segments_in_db(session_factory, clip_id)[1][:2] == (55, 95)
    page.locator(".segment-item").nth(1).locator(".segment-select").click()
    page.locator("#timeline").focus()
    page.keyboard.press("End")
    page.keyboard.press("}")
    wait_saved(page, f"now frames 55–{n}")
    assert segments_in_db(session_factory, clip_id)[1][:2] == (55, n)
    # Delete asks nothing: the toast's Undo (or Ctrl+Z) brings the segment back.
    dialogs = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
    page.keyboard.press("Delete")
    wait_saved(page, "deleted")
    assert len(segments_in_db(session_factory, clip_id)) == 1
    expect(page.locator("#toast")).to_contain_text("Segment 2 deleted")
    page.locator("#toast .toast-action").click()
    wait_saved(page, "undone: segment 2 deleted")
    assert [s[:2] for s in segments_in_db(session_factory, clip_id)] == [(10, 40), (55, n)]
    assert dialogs == []


def test_segment_page_undo_redo_bulk_pairing_numbers_and_overview(
    live_server, page, session_factory, settings
):
    make_user(session_factory, "researcher", name="ursa")
    clip_id, junction, n = add_walk_squat_clip(session_factory, settings.media_dir)
    annotator, _ = make_user(session_factory, "annotator", name="abel")
    early = add_annotation(session_factory, clip_id, annotator.id, "a person walks forward", 0.5)
    late = add_annotation(
        session_factory, clip_id, annotator.id, "a person squats down low", junction + 1.0
    )
    dialogs = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
    sign_in(page, live_server, "ursa")
    page.goto(f"{live_server}/clips/{clip_id}/segment")
    page.wait_for_selector("#timeline[data-loaded=true]")
    expect(page.locator("#undo")).to_be_disabled()
    timeline = page.locator("#timeline")

    # Create by keys, then undo (the segment is gone) and redo (it is back, same frames).
    timeline.focus()
    page.keyboard.press("Home")
    for _ in range(10):
        page.keyboard.press(".")
    page.keyboard.press("[")
    page.keyboard.press("Shift+.")
    page.keyboard.press("]")
    page.keyboard.press("Enter")
    wait_saved(page, "segment frames 10–")
    end = 10 + round(settings_fps(session_factory, clip_id))
    assert [s[:2] for s in segments_in_db(session_factory, clip_id)] == [(10, end)]
    page.keyboard.press("Control+z")
    wait_saved(page, "undone: new segment")
    assert segments_in_db(session_factory, clip_id) == []
    page.keyboard.press("Control+Shift+z")
    wait_saved(page, "redone: new segment")
    assert [s[:2] for s in segments_in_db(session_factory, clip_id)] == [(10, end)]

    # Link a sentence by clicking it, move the end with }, then undo both, newest first.
    page.locator(".segment-item .segment-select").first.click()
    page.locator(f'.sentence-item[data-annotation-id="{early}"] .sentence-toggle').click()
    wait_saved(page, "sentence linked to segment 1")
    timeline.focus()
    page.keyboard.press("End")
    page.keyboard.press("}")
    wait_saved(page, f"segment 1 now frames 10–{n}")
    assert segments_in_db(session_factory, clip_id)[0] == (10, n, [early])
    page.keyboard.press("Control+z")
    wait_saved(page, "undone: segment 1 now frames")
    assert segments_in_db(session_factory, clip_id)[0] == (10, end, [early])
    page.click("#undo")
    wait_saved(page, "undone: sentence linked")
    assert segments_in_db(session_factory, clip_id)[0] == (10, end, [])
    page.keyboard.press("Control+y")
    wait_saved(page, "redone: sentence linked")
    assert segments_in_db(session_factory, clip_id)[0] == (10, end, [early])

    # Bulk: the suggested boundaries become segments (none overlapping the existing one) and
    # the sentences inside are linked; the list and the bars count 1..n along the clip.
    page.locator("#undo").click()  # unlink again, so the pairing can link it
    wait_saved(page, "undone: sentence linked")
    page.click('[data-pair-action="boundaries"]')
    wait_saved(page, "suggested boundaries as segments")
    expect(page.locator("#pairing-result")).to_contain_text("segments created")
    rows = segments_in_db(session_factory, clip_id)
    assert len(rows) >= 2
    labels = page.locator(".segment-item .segment-select strong").all_inner_texts()
    assert labels == [f"Segment {i}" for i in range(1, len(rows) + 1)]
    linked = {a for _, _, ids in rows for a in ids}
    assert late in linked
    shoot_sizes(page, "segment-bulk")
    page.keyboard.press("Control+z")
    wait_saved(page, "undone: suggested boundaries")
    assert segments_in_db(session_factory, clip_id) == [(10, end, [])]

    # Zoomed in, the overview strip shows the whole clip; a click on it moves the view there.
    expect(page.locator("#overview")).to_be_hidden()
    page.click("#zoom-in")
    page.click("#zoom-in")
    expect(page.locator("#overview")).to_be_visible()
    before = timeline.get_attribute("data-view")
    box = page.locator("#overview").bounding_box()
    page.mouse.click(box["x"] + box["width"] * 0.05, box["y"] + box["height"] / 2)
    after = timeline.get_attribute("data-view")
    assert after != before and after.startswith("0-"), (before, after)
    shoot_sizes(page, "segment-zoomed")
    page.click("#zoom-fit")
    expect(page.locator("#overview")).to_be_hidden()
    assert dialogs == []


def settings_fps(session_factory, clip_id: int) -> float:
    from app.clips.models import Clip

    with session_factory() as session:
        return session.get(Clip, clip_id).fps


def test_the_models_proposed_segments_are_accepted_adjusted_or_rejected(
    live_server, page, session_factory, settings
):
    from sqlalchemy import update

    from app.annotation.models import SegmentDraftRejection
    from app.clips.models import Clip

    make_user(session_factory, "researcher", name="rhea")
    annotator, _ = make_user(session_factory, "annotator", name="abe")
    clip_id, junction, n = add_walk_squat_clip(session_factory, settings.media_dir)
    with session_factory() as session:
        fps = session.get(Clip, clip_id).fps
        cut = round(junction * fps) / fps
        # The worker's drafts of the clip (tests/training/test_uncertainty.py writes real ones).
        pieces = [
            {
                "start_s": 0.0,
                "end_s": cut,
                "sentence": "a person walks forward",
                "predicate": "walks forward",
                "probability": 0.8,
            },
            {
                "start_s": cut,
                "end_s": n / fps,
                "sentence": "a person squats down",
                "predicate": "squats down",
                "probability": 0.6,
            },
        ]
        session.execute(
            update(Clip).where(Clip.id == clip_id).values(drafts=pieces, uncertainty_model=3)
        )
        session.commit()
    walking = add_annotation(session_factory, clip_id, annotator.id, "a person walks ahead", 1.0)
    squatting = add_annotation(
        session_factory, clip_id, annotator.id, "a person squats down low", junction + 0.5
    )
    split = round(cut * fps)

    sign_in(page, live_server, "rhea")
    page.goto(f"{live_server}/clips/{clip_id}/segment")
    page.wait_for_selector("#timeline[data-loaded=true]")
    proposals = page.locator("#proposal-list .proposal")
    expect(proposals).to_have_count(2)
    expect(proposals.first).to_contain_text("“a person walks forward” 80% sure")
    expect(proposals.first).to_contain_text("1 sentence inside")
    shoot(page, "segment-drafts")
    # The model's least sure piece first (the squat, 60%), and back to time order.
    page.select_option("#proposal-order", "uncertain")
    expect(proposals.first).to_contain_text("“a person squats down” 60% sure")
    page.select_option("#proposal-order", "time")
    expect(proposals.first).to_contain_text("“a person walks forward” 80% sure")

    # Accept: the piece becomes a segment with the sentences written inside it.
    proposals.first.get_by_role("button", name="Accept").click()
    wait_saved(page, f"segment frames 0–{split}")
    expect(proposals).to_have_count(1)
    assert segments_in_db(session_factory, clip_id) == [(0, split, [walking])]
    expect(page.locator(".segment-item").first).to_contain_text("model v3, accepted")

    # Adjust: the piece fills the new segment's fields; a changed end is an adjusted segment.
    proposals.first.get_by_role("button", name="Adjust").click()
    expect(page.locator("#sel-start")).to_have_value(str(split))
    expect(page.locator("#sel-end")).to_have_value(str(n))
    expect(page.locator("#selection-state")).to_contain_text("the model's proposal")
    page.fill("#sel-end", str(n - 5))
    page.press("#sel-end", "Enter")
    wait_saved(page, f"segment frames {split}–{n - 5}")
    expect(proposals).to_have_count(0)
    with session_factory() as session:
        saved = session.scalars(select(Segment).where(Segment.clip_id == clip_id)).all()
        assert sorted((s.start_frame, s.provenance, s.draft_model) for s in saved) == [
            (0, "draft-accepted", 3),
            (split, "draft-adjusted", 3),
        ]
    assert segments_in_db(session_factory, clip_id)[1] == (split, n - 5, [squatting])

    # Undo brings the proposal back; rejected, it is gone for this model version.
    page.locator("#timeline").focus()
    page.keyboard.press("Control+z")
    wait_saved(page, "undone: new segment")
    expect(proposals).to_have_count(1)
    proposals.first.get_by_role("button", name="Reject").click()
    wait_saved(page, "rejected")
    expect(proposals).to_have_count(0)
    page.reload()
    page.wait_for_selector("#timeline[data-loaded=true]")
    expect(proposals).to_have_count(0)
    with session_factory() as session:
        rejected = session.scalars(select(SegmentDraftRejection)).all()
        assert [(r.start_frame, r.end_frame, r.model_version) for r in rejected] == [(split, n, 3)]


def test_the_timeline_fills_its_column_on_a_phone(live_server, browser, session_factory, settings):
    """Issue 19, bug 8: at 390 px the timeline stayed at its canvas's default 300 px."""
    make_user(session_factory, "researcher", name="rhea")
    clip_id, _, _ = add_walk_squat_clip(session_factory, settings.media_dir)
    context = browser.new_context(viewport={"width": 390, "height": 844})
    page = context.new_page()
    try:
        sign_in(page, live_server, "rhea")
        page.goto(f"{live_server}/clips/{clip_id}/segment")
        page.wait_for_selector("#timeline[data-loaded=true]")
        widths = page.evaluate(
            """() => [document.querySelector('#timeline').getBoundingClientRect().width,
                     document.querySelector('.seg-layout').getBoundingClientRect().width]"""
        )
        timeline, column = widths
        assert timeline >= column - 4, widths
    finally:
        context.close()
