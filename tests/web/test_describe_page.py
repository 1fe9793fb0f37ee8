"""Describe page in Chromium: sentences with probabilities and symbols for an uploaded clip."""

from __future__ import annotations

import re

import numpy as np
import pytest
from playwright.sync_api import expect
from sqlalchemy import select

from app.annotation.models import Segment
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.motion.bvh import parse_bvh, write_bvh
from tests.utils import make_user, written_with_subject
from tests.utils.browser import shoot, sign_in, wait_for_js
from tests.utils.training import build_training_data, train_now

MARKUP_SENTENCE = "<b>x</b> a person walks"
MARKUP_FILENAME = '<img src=x onerror="window.pwned=1">.bvh'


def test_describe_upload_shows_sentences_and_symbols(live_server, page, app, session_factory):
    user, _ = make_user(session_factory, "researcher", name="dora")
    settings = app.state.settings
    build_training_data(
        session_factory,
        settings.media_dir,
        user.id,
        clips_per_action=2,
        extra_sentences={"walk": MARKUP_SENTENCE},
    )
    train_now(session_factory, settings, user.id)
    query = make_clip("walk", rng=np.random.default_rng(7)).encode()

    sign_in(page, live_server, "dora")
    page.goto(f"{live_server}/describe")
    page.set_input_files(
        "#describe-file",
        files=[{"name": MARKUP_FILENAME, "mimeType": "text/plain", "buffer": query}],
    )
    page.fill("#describe-k", "4")
    page.keyboard.press("Enter")  # submits the form from the k field
    sentences = page.locator("#sentences li.sentence")
    expect(sentences.first).to_be_visible(timeout=15_000)
    n = sentences.count()
    assert 1 <= n <= 4
    texts = sentences.locator(".sentence-text").all_inner_texts()
    assert all(t.strip() for t in texts)
    # Each sentence's own probability of describing the motion, as the API gives it.
    shares = [int(s.rstrip("%")) for s in sentences.locator(".prob-value").all_inner_texts()]
    assert all(0 <= p <= 100 for p in shares)
    widths = sentences.locator(".prob-bar").evaluate_all("els => els.map(e => e.style.width)")
    assert widths == [f"{p}%" for p in shares]
    # "Not sure" shows exactly when the top sentence is less likely right than not.
    if shares[0] != 50:
        assert page.locator("#not-sure").is_hidden() == (shares[0] > 50)

    # The file name is user text: shown as typed, never parsed as markup.
    expect(page.locator("#result-meta")).to_contain_text(MARKUP_FILENAME)
    # The order and the figure answer different questions; the page says which is which.
    expect(page.locator("#result-meta")).to_contain_text("in the order the crowd would")
    expect(page.locator("#result-meta")).to_contain_text("meaning describes the motion")
    assert page.evaluate("window.pwned") is None
    assert page.locator("#result img, #result b").count() == 0

    symbols = page.locator("#symbols li.symbol")
    expect(symbols.first).to_contain_text("log-likelihood")
    link = symbols.locator("a.segment-ref").first
    segment_id = int(link.inner_text().split()[-1])
    with session_factory() as session:
        clip_id = session.get(Segment, segment_id).clip_id
    shoot(page, "describe")
    link.click()
    page.wait_for_url(re.compile(rf"/clips/{clip_id}/segment#segment-{segment_id}$"))


def test_describe_timeline_strip_and_subject(live_server, page, app, session_factory):
    user, _ = make_user(session_factory, "researcher", name="tina")
    build_training_data(session_factory, app.state.settings.media_dir, user.id, clips_per_action=2)
    train_now(session_factory, app.state.settings, user.id)
    rng = np.random.default_rng(11)
    first, second = parse_bvh(make_clip("walk", rng=rng)), parse_bvh(make_clip("squat", rng=rng))
    joined = write_bvh(
        type(first)(
            joints=first.joints,
            frame_time=first.frame_time,
            frames=np.concatenate([first.frames, second.frames]),
            channel_offsets=first.channel_offsets,
        )
    ).encode()
    sign_in(page, live_server, "tina")
    page.goto(f"{live_server}/describe")
    page.set_input_files(
        "#describe-file", files=[{"name": "two.bvh", "mimeType": "text/plain", "buffer": joined}]
    )
    page.fill("#describe-subject", "She")
    page.check("#describe-timeline")
    page.check("#describe-preview")
    page.click("#describe-submit")
    expect(page.locator("#sentences li.sentence").first).to_be_visible(timeout=15_000)
    for text in page.locator("#sentences .sentence-text").all_inner_texts():
        assert written_with_subject(text, "she")
    pieces = page.locator("#timeline-strip .timeline-piece")
    expect(page.locator("#timeline")).to_be_visible()
    assert pieces.count() >= 1
    # To scale on a time ruler (issue 19 item 12): each bar as wide as its share of the clip,
    # side by side, with a numbered list that stays readable.
    geometry = page.evaluate(
        """() => { const strip = document.querySelector('#timeline-strip').getBoundingClientRect();
          return [...document.querySelectorAll('#timeline-strip .timeline-piece')].map((b) => {
            const r = b.getBoundingClientRect();
            return [(r.left - strip.left) / strip.width, r.width / strip.width,
                    Number(b.dataset.start)]; }); }"""
    )
    assert geometry[0][0] == pytest.approx(0.0, abs=0.01)
    assert sum(w for _, w, _ in geometry) == pytest.approx(1.0, abs=0.02)
    for (left, width, _), (next_left, _, _) in zip(geometry, geometry[1:], strict=False):
        assert left + width == pytest.approx(next_left, abs=0.01)
    assert page.locator("#timeline-ruler .ruler-tick").count() >= 2
    expect(page.locator("#timeline-list li")).to_have_count(pieces.count())
    pieces.first.click()
    expect(pieces.first).to_have_attribute("aria-pressed", "true")
    expect(page.locator("#timeline-detail")).to_contain_text("0.00")
    expect(page.locator("#timeline-detail")).to_contain_text("she ")
    # The upload's preview video (issue 19 item 12): the worker renders it (run here, as the
    # live server has no worker), the page follows it and plays the piece chosen.
    expect(page.locator("#preview-status")).to_contain_text("Rendering the preview")
    from app.jobs.models import Job
    from worker import jobs as worker_jobs

    with session_factory() as session:
        job = session.scalars(select(Job).where(Job.kind == "preview")).one()
        worker_jobs.preview(session, job, media_dir=app.state.settings.media_dir)
    expect(page.locator("#preview-status")).to_contain_text(
        "Preview video kept until", timeout=10_000
    )
    expect(page.locator("#describe-video")).to_be_visible()
    wait_for_js(page, "document.getElementById('describe-player').readyState > 0")
    pieces.last.click()
    start = float(pieces.last.get_attribute("data-start"))
    wait_for_js(
        page,
        f"Math.abs(document.getElementById('describe-player').currentTime - {start}) < 0.6",
    )
    shoot(page, "describe-timeline")


# Each strip number and ruler label fully inside its box and 6 px clear of its neighbours; the page
# no wider than the screen; one readable list row per piece.
TIMELINE_LAYOUT = """() => {
  const box = (e) => e.getBoundingClientRect();
  const pieces = [...document.querySelectorAll('#timeline-strip .timeline-piece')];
  const clipped = pieces.filter((p) => {
    const b = box(p), n = box(p.querySelector('.timeline-index'));
    return n.width > 0 && (n.left < b.left - 0.5 || n.right > b.right + 0.5);
  }).map((p) => p.querySelector('.timeline-index').textContent);
  const ticks = [...document.querySelectorAll('#timeline-ruler .ruler-tick')].map(box);
  const ruler = box(document.querySelector('#timeline-ruler'));
  const crowded = ticks.filter((t, i) => (i > 0 && t.left < ticks[i - 1].right + 6)
                                         || t.right > ruler.right + 0.5).length;
  const rows = [...document.querySelectorAll('#timeline-list li')];
  return { n: pieces.length, clipped, crowded, n_ticks: ticks.length,
           rows_hidden: rows.filter((r) => box(r).height === 0 || r.scrollWidth > r.clientWidth
                                           + 1).length,
           page_wider: document.documentElement.scrollWidth > window.innerWidth };
}"""


@pytest.mark.parametrize("width", [1366, 390])
def test_describe_timeline_of_thirteen_motions_stays_readable(
    live_server, page, app, session_factory, width
):
    """Issue 19 item 12: a clip of 13 motions back to back (walk, squat, wave in turn, 5 s
    each) gives 13 or more pieces (17 when written), drawn to scale and readable at a laptop's
    and a phone's width: numbers that do not fit a narrow piece are left out, not cut."""
    user, _ = make_user(session_factory, "researcher", name="tom")
    build_training_data(session_factory, app.state.settings.media_dir, user.id, clips_per_action=2)
    train_now(session_factory, app.state.settings, user.id)
    rng = np.random.default_rng(13)
    actions = ("walk", "squat", "wave")
    parts = [parse_bvh(make_clip(actions[i % 3], rng=rng, duration_s=5.0)) for i in range(13)]
    joined = write_bvh(
        type(parts[0])(
            joints=parts[0].joints,
            frame_time=parts[0].frame_time,
            frames=np.concatenate([p.frames for p in parts]),
            channel_offsets=parts[0].channel_offsets,
        )
    ).encode()
    page.set_viewport_size({"width": width, "height": 844})
    sign_in(page, live_server, "tom")
    page.goto(f"{live_server}/describe")
    page.set_input_files(
        "#describe-file",
        files=[{"name": "thirteen.bvh", "mimeType": "text/plain", "buffer": joined}],
    )
    page.check("#describe-timeline")
    page.click("#describe-submit")
    expect(page.locator("#timeline")).to_be_visible(timeout=20_000)
    layout = page.evaluate(TIMELINE_LAYOUT)
    print(f"{width} px: {layout}")
    assert layout["n"] >= 13, layout
    assert layout["clipped"] == [], layout
    assert layout["crowded"] == 0 and layout["n_ticks"] >= 3, layout
    assert layout["rows_hidden"] == 0 and not layout["page_wider"], layout
    expect(page.locator("#timeline-list li")).to_have_count(layout["n"])
    # Every piece can be chosen, the last one too, and says its times.
    page.locator("#timeline-strip .timeline-piece").last.click()
    expect(page.locator("#timeline-detail")).to_contain_text("65.00 s")
    shoot(page, f"describe-timeline-13-{width}")


def test_describe_without_model_says_so(live_server, page, session_factory):
    make_user(session_factory, "annotator", name="nico")
    sign_in(page, live_server, "nico")
    page.goto(f"{live_server}/describe")
    page.set_input_files(
        "#describe-file",
        files=[
            {
                "name": "w.bvh",
                "mimeType": "text/plain",
                "buffer": make_clip("walk", rng=np.random.default_rng(1)).encode(),
            }
        ],
    )
    page.click("#describe-submit")
    notice = page.locator("#no-model")
    expect(notice).to_be_visible()
    expect(notice).to_contain_text("No model yet")
    expect(notice.locator("a")).to_have_attribute("href", "/models")
    expect(page.locator("#result")).to_be_hidden()


def test_describe_errors_next_to_fields_then_library_clip(live_server, page, app, session_factory):
    user, _ = make_user(session_factory, "researcher", name="bert")
    build_training_data(session_factory, app.state.settings.media_dir, user.id, clips_per_action=1)
    train_now(session_factory, app.state.settings, user.id)
    sign_in(page, live_server, "bert")
    page.goto(f"{live_server}/describe")
    page.click("#describe-submit")
    expect(page.locator("#file-error")).to_have_text("Choose a BVH file to describe.")
    page.set_input_files(
        "#describe-file",
        files=[{"name": "bad.bvh", "mimeType": "text/plain", "buffer": b"HIERARCHY\nROOT x\n"}],
    )
    page.fill("#describe-start", "2")
    page.fill("#describe-end", "1")
    page.keyboard.press("Enter")
    expect(page.locator("#range-error")).to_contain_text("must be after start")
    page.fill("#describe-end", "")
    page.fill("#describe-start", "")
    page.keyboard.press("Enter")
    # The reader's own message, next to the file field.
    expect(page.locator("#file-error")).to_contain_text("not a valid BVH file")
    expect(page.locator("#describe-file")).to_have_attribute("aria-invalid", "true")

    # A library clip: its stored BVH is fetched and described.
    page.check('input[name="source"][value="library"]')
    expect(page.locator("#describe-file")).to_be_hidden()
    with session_factory() as session:
        wave_id = session.query(Clip).filter_by(name="wave_01.bvh").one().id
    page.select_option("#describe-clip", value=str(wave_id))
    page.fill("#describe-end", "1.5")
    page.keyboard.press("Enter")
    expect(page.locator("#sentences li.sentence").first).to_be_visible()
    expect(page.locator("#result-meta")).to_contain_text("wave_01.bvh, 0–1.5 s")

    # A new request with two problems: both show at once, and the old result goes away.
    page.fill("#describe-start", "3")
    page.fill("#describe-end", "2")
    page.fill("#describe-k", "0")
    page.click("#describe-submit")
    expect(page.locator("#range-error")).to_contain_text("must be after start")
    expect(page.locator("#k-error")).to_contain_text("whole number from 1")
    expect(page.locator("#result")).to_be_hidden()
