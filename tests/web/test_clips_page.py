"""The clips page in Chromium: library grid with posters and live badges, search and filter,
several uploads at once with a per-file outcome."""

from __future__ import annotations

import numpy as np
from sqlalchemy import func, select

from app.clips import service as clip_service
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from tests.utils import add_annotation, make_user
from tests.utils.browser import shoot, shoot_sizes, sign_in, wait_for_js
from tests.utils.clips import render_clip

TIMEOUT_MS = 15_000


def add_clip(session_factory, media_dir, action: str, seed: int, name: str) -> int:
    data = make_clip(action, rng=np.random.default_rng(seed), duration_s=2.5).encode()
    with session_factory() as session:
        clip, created = clip_service.create_from_upload(
            session=session, media_dir=media_dir, filename=name, data=data, uploaded_by=None
        )
        assert created
        return clip.id


def card(page, clip_id: int):
    return page.locator(f'.clip-card[data-clip-id="{clip_id}"]')


def test_clips_page_lists_posters_badges_search_and_live_status(
    live_server, page, session_factory, settings
):
    _, _ = make_user(session_factory, "researcher", name="rhea")
    annotator, _ = make_user(session_factory, "annotator", name="abe")
    media = settings.media_dir
    hostile = "<img src=x onerror=alert(1)>.bvh"
    ready_id = add_clip(session_factory, media, "squat", 1, "squat-deep.bvh")
    pending_id = add_clip(session_factory, media, "wave", 2, hostile)
    rendered = render_clip(session_factory, media, ready_id)
    add_annotation(session_factory, ready_id, annotator.id, "a person squats down slowly", 1.0)
    with session_factory() as session:  # as the worker's uncertainty job leaves it
        session.get(Clip, ready_id).uncertainty = 0.62
        session.get(Clip, ready_id).uncertainty_model = 3
        session.commit()
    dialogs = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))

    sign_in(page, live_server, "rhea")
    page.goto(f"{live_server}/clips")
    assert page.locator(".clip-card").count() == 2
    assert card(page, ready_id).locator(".clip-counts").inner_text() == "1 sentence · 0 segments"
    doubt = card(page, ready_id).locator('[data-role="uncertainty"]')
    assert doubt.inner_text().strip() == "· model 3: 62 % unsure"
    assert card(page, pending_id).locator('[data-role="uncertainty"]').count() == 0
    assert card(page, pending_id).locator(".clip-name").inner_text() == hostile  # shown as text
    assert card(page, pending_id).locator('[data-role="status"]').inner_text() == "pending"
    assert card(page, ready_id).locator(".clip-name a").get_attribute("href") == (
        f"/clips/{ready_id}/segment"
    )
    if rendered:
        badge = card(page, ready_id).locator('[data-role="status"]')
        assert badge.inner_text() == "ready"
        poster = card(page, ready_id).locator("img.clip-poster")
        wait_for_js(
            page, "img => img.complete && img.naturalWidth > 0", arg=poster.element_handle()
        )

    # Search by a word of the sentences, then by render status.
    page.fill("#clip-q", "squats")
    page.keyboard.press("Enter")
    wait_for_js(page, "document.querySelectorAll('.clip-card').length === 1")
    assert card(page, ready_id).count() == 1
    assert "matching sentences with “squats”" in page.locator("#clips-total").inner_text()
    page.fill("#clip-q", "")
    page.keyboard.press("Enter")
    wait_for_js(page, "document.querySelectorAll('.clip-card').length === 2")
    page.select_option("#clip-status", "pending")
    wait_for_js(page, "document.querySelectorAll('.clip-card').length === 1")
    assert card(page, pending_id).count() == 1
    page.select_option("#clip-status", "")
    wait_for_js(page, "document.querySelectorAll('.clip-card').length === 2")

    # The model's least sure first (unscored clips last), and back to the oldest first.
    first_card = "document.querySelector('.clip-card').dataset.clipId"
    with session_factory() as session:
        session.get(Clip, pending_id).uncertainty = 0.9
        session.get(Clip, pending_id).uncertainty_model = 3
        session.commit()
    page.select_option("#clip-order", "uncertain")
    wait_for_js(page, f"{first_card} === '{pending_id}'")
    assert "the model's least sure first" in page.locator("#clips-total").inner_text()
    assert "order=uncertain" in page.url
    page.reload()
    wait_for_js(page, f"{first_card} === '{pending_id}'")
    page.select_option("#clip-order", "oldest")
    wait_for_js(page, f"{first_card} === '{ready_id}'")

    # A clip rendered while the page is open: its badge turns ready by itself.
    if render_clip(session_factory, media, pending_id):
        page.wait_for_selector(
            f'.clip-card[data-clip-id="{pending_id}"] [data-role="status"]:text("ready")',
            timeout=TIMEOUT_MS,
        )
        assert card(page, pending_id).locator("img.clip-poster").count() == 1
    assert dialogs == []


def test_clips_page_uploads_two_files_with_per_file_outcome(
    live_server, page, session_factory, settings
):
    make_user(session_factory, "researcher", name="ruth")
    bow_id = add_clip(session_factory, settings.media_dir, "bow", 3, "bow.bvh")
    render_clip(session_factory, settings.media_dir, bow_id)
    good = make_clip("walk", rng=np.random.default_rng(5), duration_s=2.0).encode()
    lines = make_clip("jump", rng=np.random.default_rng(6), duration_s=1.0).splitlines()
    frames_at = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
    lines[frames_at + 3] = "0.0 1.0 oops 2.0"  # a broken data row
    broken = "\n".join(lines).encode()

    sign_in(page, live_server, "ruth")
    page.goto(f"{live_server}/clips")
    assert page.locator(".clip-card").count() == 1
    page.set_input_files(
        "#upload-files",
        [
            {"name": "good-walk.bvh", "mimeType": "text/plain", "buffer": good},
            {"name": "broken-jump.bvh", "mimeType": "text/plain", "buffer": broken},
        ],
    )
    good_row = page.locator(".upload-item", has_text="good-walk.bvh")
    bad_row = page.locator(".upload-item", has_text="broken-jump.bvh")
    page.wait_for_selector('.upload-item[data-state="uploaded"]', timeout=TIMEOUT_MS)
    page.wait_for_selector('.upload-item[data-state="error"]', timeout=TIMEOUT_MS)
    assert "uploaded as clip #" in good_row.locator(".upload-status").inner_text()
    assert good_row.locator("progress").evaluate("p => p.value") == 100
    error = bad_row.locator(".upload-status").inner_text()
    assert "broken-jump.bvh: not a valid BVH file" in error and "line" in error, error
    wait_for_js(page, "document.querySelectorAll('.clip-card').length === 2")
    new_card = page.locator(".clip-card", has_text="good-walk.bvh")
    assert new_card.locator('[data-role="status"]').inner_text() == "pending"
    new_id = int(new_card.get_attribute("data-clip-id"))
    if render_clip(session_factory, settings.media_dir, new_id):  # the badge follows by itself
        new_card.locator('[data-role="status"]:text("ready")').wait_for(timeout=TIMEOUT_MS)
        new_card.locator("img.clip-poster").wait_for(timeout=TIMEOUT_MS)
        wait_for_js(
            page,
            "() => [...document.querySelectorAll('img.clip-poster')]"
            ".every(img => img.complete && img.naturalWidth > 0)",
        )
    shoot(page, "clips")

    # The same file dropped on the drop zone again: reported as a duplicate, not stored twice.
    page.evaluate(
        """([name, text]) => {
            const transfer = new DataTransfer();
            transfer.items.add(new File([text], name, {type: "text/plain"}));
            const zone = document.getElementById("dropzone");
            zone.dispatchEvent(new DragEvent("dragover", {dataTransfer: transfer, bubbles: true,
                                                          cancelable: true}));
            zone.dispatchEvent(new DragEvent("drop", {dataTransfer: transfer, bubbles: true,
                                                      cancelable: true}));
        }""",
        ["again-walk.bvh", good.decode()],
    )
    page.wait_for_selector('.upload-item[data-state="duplicate"]', timeout=TIMEOUT_MS)
    duplicate = page.locator('.upload-item[data-state="duplicate"] .upload-status').inner_text()
    assert duplicate.startswith("already uploaded as clip #") and "good-walk.bvh" in duplicate
    with session_factory() as session:
        names = sorted(session.scalars(select(Clip.name)))
        assert names == ["bow.bvh", "good-walk.bvh"]
        assert session.scalar(select(func.count()).select_from(Clip)) == 2


def test_clips_page_needs_researcher(live_server, page, session_factory):
    make_user(session_factory, "annotator", name="ann")
    sign_in(page, live_server, "ann")
    response = page.goto(f"{live_server}/clips")
    assert response.status == 403
    assert "researcher" in page.locator("main").inner_text()
    response = page.goto(f"{live_server}/clips/1/segment")
    assert response.status == 403


def test_clips_page_bulk_pairing_broken_flags_full_names_and_upload_rows(
    live_server, page, session_factory, settings
):
    from playwright.sync_api import expect

    from app.annotation.models import Segment, TaskSkip

    make_user(session_factory, "researcher", name="rolf")
    annotators = [make_user(session_factory, "annotator")[0] for _ in range(2)]
    media = settings.media_dir
    names = [
        "dataset-1_walk-right_feminine_001.bvh",
        "dataset-1_walk-right_feminine_002.bvh",
        "x.bvh",
    ]
    ids = [add_clip(session_factory, media, "bow", i, n) for i, n in enumerate(names)]
    for clip_id in ids:
        add_annotation(session_factory, clip_id, annotators[0].id, "a person bows down", 1.0)
    with session_factory() as session:
        session.add_all(
            TaskSkip(
                annotator_id=a.id,
                clip_id=ids[2],
                time_s=0.5,
                reason="broken_video",
                comment="the figure jumps about" if i == 0 else None,
            )
            for i, a in enumerate(annotators)
        )
        session.commit()
    sign_in(page, live_server, "rolf")
    page.goto(f"{live_server}/clips")

    # Names that differ only at the end show whole (wrapped, never cut).
    for clip_id, name in zip(ids, names, strict=True):
        title = card(page, clip_id).locator("h2.clip-name")
        expect(title).to_have_text(name)
        assert title.evaluate("e => e.scrollWidth <= e.clientWidth + 1"), name

    # Reported broken by two annotators: flagged, with their comment, until dealt with.
    broken = card(page, ids[2])
    expect(broken.locator('[data-role="broken"]')).to_have_text("⚑ reported broken by 2 annotators")
    page.check("#clip-flagged")
    wait_for_js(page, "document.querySelectorAll('.clip-card').length === 1")
    broken.locator(".clip-reports summary").click()
    expect(broken.locator(".clip-report-list")).to_contain_text("the figure jumps about")
    broken.get_by_role("button", name="Mark as dealt with").click()
    expect(broken.locator('[data-role="broken"]')).to_have_count(0)
    page.uncheck("#clip-flagged")
    wait_for_js(page, "document.querySelectorAll('.clip-card').length === 3")

    # A selection of two clips: one whole-clip segment each, with the sentences linked.
    card(page, ids[0]).locator(".clip-pick").check()
    card(page, ids[1]).locator(".clip-pick").check()
    expect(page.locator("#bulk-count")).to_have_text("· 2 clips selected")
    page.click('[data-bulk-action="whole_clip"]')
    expect(page.locator("#bulk-result")).to_contain_text("2 clips: 2 segments created, 2 sentences")
    expect(card(page, ids[0]).locator(".clip-counts")).to_have_text("1 sentence · 1 segment")
    # Per clip, from its card; again on a paired clip: nothing new, and it says why.
    card(page, ids[2]).locator(".clip-pair summary").click()
    card(page, ids[2]).locator('[data-action="whole_clip"]').click()
    expect(card(page, ids[2]).locator(".clip-counts")).to_have_text("1 sentence · 1 segment")
    card(page, ids[0]).locator(".clip-pair summary").click()
    card(page, ids[0]).locator('[data-action="whole_clip"]').click()
    expect(page.locator("#bulk-result")).to_contain_text("would overlap")
    with session_factory() as session:
        segments = session.scalars(select(Segment).order_by(Segment.clip_id)).all()
        assert [(s.clip_id, s.start_frame, len(s.annotations)) for s in segments] == [
            (i, 0, 1) for i in ids
        ]
    shoot_sizes(page, "clips-bulk")

    # An upload's row follows its render to "video ready", then can be dismissed.
    walk = make_clip("walk", rng=np.random.default_rng(9), duration_s=1.5).encode()
    page.set_input_files(
        "#upload-files", [{"name": "new-walk.bvh", "mimeType": "text/plain", "buffer": walk}]
    )
    row = page.locator(".upload-item", has_text="new-walk.bvh")
    expect(row.locator('[data-role="render"]')).to_have_text("rendering queued")
    new_id = int(page.locator(".clip-card", has_text="new-walk.bvh").get_attribute("data-clip-id"))
    if render_clip(session_factory, media, new_id):
        expect(row.locator('[data-role="render"]')).to_have_text("video ready", timeout=TIMEOUT_MS)
    row.get_by_role("button", name="Dismiss new-walk.bvh").click()
    expect(page.locator(".upload-item")).to_have_count(0)


def test_a_common_word_says_at_least_in_the_pager(
    live_server, page, session_factory, settings, monkeypatch
):
    """A word search past SEARCH_COUNT_CAP matches says "at least" (the page's first render and
    a search typed on it alike), and still lists every clip it finds."""
    from app.annotation import clip_library as library

    monkeypatch.setattr(library, "SEARCH_COUNT_CAP", 1)
    make_user(session_factory, "researcher", name="rhea")
    annotator, _ = make_user(session_factory, "annotator", name="abe")
    media = settings.media_dir
    for seed, action in enumerate(("walk", "wave")):
        clip_id = add_clip(session_factory, media, action, seed, f"{action}.bvh")
        add_annotation(session_factory, clip_id, annotator.id, "a person walks and waves", 1.0)
    sign_in(page, live_server, "rhea")
    page.goto(f"{live_server}/clips?q=walks")
    total = page.locator("#clips-total")
    wait_for_js(page, "document.querySelectorAll('.clip-card').length === 2")
    assert total.inner_text().startswith("at least 1 clip matching sentences with “walks”")
    assert "(showing 2)" in total.inner_text()
    assert page.locator("#clip-more").is_hidden()  # the last page came back short
    page.fill("#clip-q", "waves")
    page.keyboard.press("Enter")
    wait_for_js(page, "document.getElementById('clips-total').textContent.includes('waves')")
    assert total.inner_text().startswith("at least 1 clip matching sentences with “waves”")
