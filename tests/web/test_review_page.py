"""The review page in Chromium: the queue with the video cued at each sentence, approve and reject
from the keyboard, an agreement flag as the way in to a bulk rejection."""

from __future__ import annotations

from playwright.sync_api import expect
from sqlalchemy import select

from app.annotation.models import Annotation, Segment
from app.web.review import QUICK_REASONS
from tests.utils import make_user
from tests.utils.browser import shoot_sizes, sign_in, wait_for_js
from tests.utils.clips import add_clips

AGREEING = "a person walks forward with long steps"


def statuses(session_factory) -> dict[int, tuple[str, str | None]]:
    with session_factory() as session:
        return {a.id: (a.status, a.review_reason) for a in session.scalars(select(Annotation))}


def test_researcher_reviews_by_keyboard_and_rejects_a_flagged_annotator_in_bulk(
    live_server, page, session_factory, settings, media
):
    make_user(session_factory, "researcher", name="rita")
    names = ["ann-a", "ann-b", "ann-c", "ann-odd"]
    users = {n: make_user(session_factory, "annotator", name=n)[0] for n in names}
    (clip_id,) = add_clips(session_factory, settings, ["walk"], media=media)
    # Four segments; three annotators agree on each, the fourth writes about something else.
    with session_factory() as session:
        for k in range(4):
            annotations = [
                Annotation(
                    clip_id=clip_id,
                    annotator_id=users[n].id,
                    time_s=1.0 + 0.5 * k,
                    subject="a person",
                    sentence=AGREEING if n != "ann-odd" else f"blue sky {k} over green hills",
                )
                for n in names
            ]
            session.add(
                Segment(clip_id=clip_id, start_frame=k, end_frame=k + 30, annotations=annotations)
            )
        session.commit()
        first = session.scalar(select(Annotation.id).order_by(Annotation.id))
    dialogs = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))

    sign_in(page, live_server, "rita")
    page.goto(f"{live_server}/review")
    expect(page.locator("#rv-counts")).to_have_text("16 pending · 0 approved · 0 rejected")
    expect(page.locator(".rv-item")).to_have_count(16)
    expect(page.locator("body")).to_have_attribute("data-current", str(first))
    # The clip plays from a second before the sentence's time (1.0 s).
    wait_for_js(
        page,
        "() => { const v = document.getElementById('rv-video');"
        " return v.readyState > 0 && v.currentTime >= 0 && v.currentTime < 2.5; }",
    )

    # A approves and moves on; R asks for the reason (the "r" is not typed), Enter rejects.
    page.keyboard.press("a")
    expect(page.locator("#rv-status")).to_contain_text("Approved")
    second = int(page.locator("body").get_attribute("data-current"))
    assert second != first
    page.keyboard.press("r")
    expect(page.locator("#rv-reason")).to_be_focused()
    expect(page.locator("#rv-reason")).to_have_value("")
    page.keyboard.press("Enter")  # no reason yet: refused, next to the field
    expect(page.locator("#rv-reason-error")).to_contain_text("Give a reason")
    page.keyboard.type("describes another moment")
    page.keyboard.press("Enter")
    expect(page.locator("#rv-status")).to_contain_text("Rejected")
    got = statuses(session_factory)
    assert got[first] == ("approved", None)
    assert got[second] == ("rejected", "describes another moment")
    expect(page.locator("#rv-counts")).to_have_text("14 pending · 1 approved · 1 rejected")
    page.keyboard.press("j")
    page.keyboard.press("k")
    shoot_sizes(page, "review")

    # Issue 19 item 9: the rejected one's history shows the verdict; U takes it back, R then
    # 1 rejects it again with the first common reason.
    page.select_option("#rv-status-filter", "rejected")
    expect(page.locator(".rv-item")).to_have_count(1)
    expect(page.locator("body")).to_have_attribute("data-current", str(second))
    history = page.locator("#rv-history-list li")
    expect(history).to_have_count(1)
    expect(history.first).to_contain_text("rejected by rita")
    expect(history.first).to_contain_text("describes another moment")
    page.keyboard.press("u")
    expect(page.locator("#rv-status")).to_contain_text("Verdict undone")
    expect(history).to_have_count(2)
    expect(history.nth(1)).to_contain_text("verdict undone by rita")
    assert statuses(session_factory)[second] == ("pending", None)
    expect(page.locator("#rv-undo")).to_be_disabled()
    page.keyboard.press("r")
    page.keyboard.press("1")
    expect(page.locator("#rv-status")).to_contain_text("Rejected")
    assert statuses(session_factory)[second] == ("rejected", QUICK_REASONS[0])
    expect(page.locator("#rv-counts")).to_have_text("14 pending · 1 approved · 1 rejected")
    page.select_option("#rv-status-filter", "pending")
    expect(page.locator(".rv-item")).to_have_count(14)
    page.locator("body").evaluate("() => document.activeElement && document.activeElement.blur()")

    # The flag is the way in: the flagged annotator's pending sentences, then all rejected.
    flagged = page.locator("#rv-flagged li", has_text="ann-odd")
    expect(flagged).to_contain_text("low agreement")
    flagged.get_by_role("button").click()
    expect(page.locator("#rv-annotator-filter")).to_have_value("ann-odd")
    expect(page.locator(".rv-item")).to_have_count(4)
    # Two ticked: the question says so once (issue 19 bug 8: "Approve 2 sentences: 2 ticked
    # sentences?"); No leaves everything as it was.
    page.locator(".rv-item .rv-pick").nth(0).check()
    page.locator(".rv-item .rv-pick").nth(1).check()
    page.select_option("#rv-bulk-verdict", "approved")
    page.click("#rv-bulk-submit")
    expect(page.locator("#rv-bulk-question")).to_have_text("Approve the 2 ticked sentences?")
    page.click("#rv-bulk-no")
    expect(page.locator("#rv-bulk-confirm")).to_be_hidden()
    page.locator(".rv-item .rv-pick").nth(0).uncheck()
    page.locator(".rv-item .rv-pick").nth(1).uncheck()
    page.check('input[name="scope"][value="flag"]')
    page.select_option("#rv-bulk-flag", "low agreement")
    page.select_option("#rv-bulk-verdict", "rejected")
    page.click("#rv-bulk-submit")
    expect(page.locator("#rv-bulk-reason-error")).to_contain_text("needs a reason")
    page.fill("#rv-bulk-reason", "does not describe the motion in the clip")
    page.click("#rv-bulk-submit")
    expect(page.locator("#rv-bulk-question")).to_contain_text("Reject 4 sentences")
    page.click("#rv-bulk-yes")
    expect(page.locator("#rv-bulk-result")).to_contain_text("Rejected 4 sentences")
    expect(page.locator(".rv-item")).to_have_count(0)
    odd = {a for a, (s, _) in statuses(session_factory).items() if s == "rejected"}
    with session_factory() as session:
        by_odd = set(
            session.scalars(
                select(Annotation.id).where(Annotation.annotator_id == users["ann-odd"].id)
            )
        )
    assert by_odd <= odd
    # Their sentences no longer count for agreement: nobody is flagged now.
    expect(page.locator("#rv-flagged")).to_contain_text("No annotator is flagged")
    shoot_sizes(page, "review-bulk")
    assert dialogs == []
