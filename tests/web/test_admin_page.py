"""Admin page in Chromium: dataset statistics with charts, users and roles, API tokens, export."""

from __future__ import annotations

import re

import httpx
from playwright.sync_api import expect

from app.annotation.models import Annotation
from app.clips.models import Clip
from app.users.models import User
from tests.utils import make_user
from tests.utils.browser import shoot, shoot_sizes, sign_in, wait_for_js
from tests.utils.training import build_training_data

# Long enough to fall outside the Tukey fences of the other sentences' lengths.
MARKUP_SENTENCE = (
    "<b>x</b> a person walks forward and then keeps on walking for a very long time across the "
    "whole room"
)


def test_admin_sees_stats_and_manages_users_and_tokens(live_server, page, app, session_factory):
    admin, _ = make_user(session_factory, "admin", name="ada")
    other, _ = make_user(session_factory, "annotator", name="otto")
    build_training_data(
        session_factory,
        app.state.settings.media_dir,
        admin.id,
        clips_per_action=2,
        extra_sentences={"walk": MARKUP_SENTENCE},
    )
    with session_factory() as session:
        first_clip = session.query(Clip).order_by(Clip.id).first()
        session.add_all(
            Annotation(
                clip_id=first_clip.id,
                annotator_id=other.id,
                time_s=1.0,
                subject="a person",
                sentence=text,
            )
            for text in ("a person walks forward", "someone is walking slowly")
        )
        session.commit()

    sign_in(page, live_server, "ada")
    page.goto(f"{live_server}/admin")
    # Statistics: counts, the sentences-per-clip histogram, sentences per annotator.
    expect(page.locator("#stat-clips .stat-value")).to_have_text("6")
    expect(page.locator("#stat-sentences .stat-value")).to_have_text("15")  # 6 * 2 + 1 + 2
    histogram = page.locator("#hist-sentences-per-clip svg.histogram")
    expect(histogram).to_be_visible()
    counts = histogram.locator("rect").evaluate_all("els => els.map(e => Number(e.dataset.count))")
    assert sum(counts) == 6  # every clip in one bin
    per_annotator = page.locator("#bars-per-annotator svg rect")
    expect(per_annotator).to_have_count(2)
    expect(page.locator("#bars-per-annotator")).to_contain_text("otto")
    # A stored sentence with markup shows as text wherever it appears.
    expect(page.locator("#outliers-table")).to_contain_text(MARKUP_SENTENCE)
    assert page.locator("#stats b").count() == 0
    # Exports: the CSV link downloads the pairs with the page's session.
    href = page.locator("#export-csv").get_attribute("href")
    response = page.request.get(f"{live_server}{href}")
    assert response.status == 200 and response.headers["content-type"].startswith("text/csv")
    assert "sentence" in response.text().splitlines()[0]
    # What goes out is chosen on the page (issue 19 item 10); the default says pending ones go.
    summary = page.locator("#export-summary")
    expect(page.locator("#export-status")).to_contain_text("Not rejected: approved and pending")
    expect(summary).to_have_text(
        "The pairs export holds 13 sentences in 6 segments of 6 clips by 1 annotator."
    )
    page.fill("#export-annotator", "otto")
    expect(summary).to_have_text(
        "The pairs export holds 0 sentences in 0 segments of 0 clips by 0 annotators."
    )
    page.check("#export-unlinked")
    expect(summary).to_contain_text("holds 2 sentences in 0 segments of 1 clip by 1 annotator")
    href = page.locator("#export-csv").get_attribute("href")
    assert "annotator=otto" in href and "include=unlinked" in href
    rows = page.request.get(f"{live_server}{href}").text().strip().splitlines()
    assert len(rows) == 3 and all("otto" in row for row in rows[1:])
    assert "include=unlinked" not in page.locator("#export-kit").get_attribute("href")
    page.fill("#export-annotator", "nobody")
    expect(page.locator("#export-error")).to_have_text("no user is called 'nobody'")
    expect(page.locator("#export-csv")).to_have_attribute("aria-disabled", "true")
    page.fill("#export-annotator", "")
    page.uncheck("#export-unlinked")
    page.select_option("#export-status", "all")
    page.fill("#export-since", "2020-01-01")
    expect(summary).to_contain_text("holds 13 sentences")
    expect(page.locator("#export-csv")).not_to_have_attribute("aria-disabled", "true")
    shoot(page, "admin")

    # Create a user from the keyboard; every problem shows at once, each next to its field.
    page.fill("#new-name", "<b>mal</b>")
    page.fill("#new-password", "short")
    page.locator("#new-name").focus()
    page.keyboard.press("Enter")
    expect(page.locator("#new-name-error")).to_contain_text("letters, digits")
    expect(page.locator("#new-password-error")).to_contain_text("at least 8 characters")
    expect(page.locator("#new-name")).to_be_focused()
    page.fill("#new-password", "")
    page.fill("#new-name", "otto")
    page.keyboard.press("Enter")
    expect(page.locator("#new-name-error")).to_contain_text("already exists")
    page.fill("#new-name", "rosa")
    page.select_option("#new-role", "researcher")
    page.fill("#new-password", "correct horse battery")
    page.keyboard.press("Enter")
    row = page.locator("#users-table tr", has_text="rosa")
    expect(row).to_be_visible()
    expect(page.locator("#new-name")).to_be_focused()
    with session_factory() as session:
        rosa = session.query(User).filter_by(name="rosa").one()
        assert rosa.role == "researcher" and rosa.password_hash
        rosa_id = rosa.id

    # Change her role, then deactivate her: each asks first, and Cancel changes nothing.
    row.locator("select.role-select").select_option("admin")
    dialog = page.locator("dialog.confirm-dialog")
    expect(dialog).to_contain_text("Make rosa an admin?")
    dialog.get_by_role("button", name="Cancel").click()
    expect(row.locator("select.role-select")).to_have_value("researcher")
    with session_factory() as session:
        assert session.get(User, rosa_id).role == "researcher"
    row.locator("select.role-select").select_option("admin")
    dialog.get_by_role("button", name="Make admin").click()
    expect(page.locator("#toast")).to_contain_text("rosa is now admin")
    row.get_by_role("button", name="Deactivate rosa").click()
    expect(dialog).to_contain_text("Deactivate rosa?")
    shoot_sizes(page, "admin-confirm")
    dialog.get_by_role("button", name="Deactivate").click()
    expect(row.locator(".badge")).to_have_text("deactivated")
    with session_factory() as session:
        rosa = session.get(User, rosa_id)
        assert (rosa.role, rosa.is_active) == ("admin", False)

    # The last active admin cannot demote themselves: the error sits in their row.
    ada_row = page.locator(f"#user-{admin.id}")
    ada_row.locator("select.role-select").select_option("annotator")
    dialog.get_by_role("button", name="Make annotator").click()
    expect(ada_row.locator(".row-error")).to_contain_text("last active admin")
    expect(ada_row.locator("select.role-select")).to_have_value("admin")

    # Issue a token for otto: shown once, works, then revoked.
    page.locator(f"#user-{other.id}").get_by_role("button", name="API tokens of otto").click()
    page.fill("#token-name", "bulk import")
    page.keyboard.press("Enter")
    token_field = page.locator("#issued-token-value")
    expect(token_field).to_be_visible()
    token = token_field.input_value()
    assert token.startswith("ms_")
    page.click("#copy-token")
    # Copied, or (without clipboard permission) selected for Ctrl+C.
    expect(page.locator("#toast")).to_contain_text(re.compile(r"Token copied|Ctrl\+C"))
    me = httpx.get(f"{live_server}/api/v1/auth/me", headers={"Authorization": f"Bearer {token}"})
    assert me.status_code == 200 and me.json()["user"]["name"] == "otto"
    token_row = page.locator("#tokens-table tr", has_text="bulk import")
    token_row.get_by_role("button", name="Revoke token bulk import").click()
    expect(token_row.locator(".badge")).to_have_text("revoked")
    me = httpx.get(f"{live_server}/api/v1/auth/me", headers={"Authorization": f"Bearer {token}"})
    assert me.status_code == 401


def test_admin_edits_the_instructions_annotators_see(live_server, page, session_factory):
    make_user(session_factory, "admin", name="adele")
    make_user(session_factory, "annotator", name="anke")
    sign_in(page, live_server, "adele")
    page.goto(f"{live_server}/admin")
    expect(page.locator("#guide-state")).to_contain_text("built-in")
    # Every problem is listed, and nothing is saved.
    page.fill("#guide-instructions", " ")
    page.fill("#guide-good", "|why without a sentence")
    page.click("#guidance-form button[type=submit]")
    errors = page.locator("#guide-error li")
    expect(errors).to_have_count(2)
    expect(errors.nth(0)).to_contain_text("instructions are empty")
    expect(errors.nth(1)).to_contain_text("good example 1 has no sentence")
    page.fill("#guide-instructions", "Say what the <b>body</b> does.\n\nOne motion per sentence.")
    page.fill("#guide-good", "a person bows deeply | one motion, how it is done")
    page.fill("#guide-bad", "nice | says nothing")
    page.click("#guidance-form button[type=submit]")
    expect(page.locator("#guide-state")).to_contain_text("Last edited by adele")

    page.context.clear_cookies()
    sign_in(page, live_server, "anke")
    page.goto(f"{live_server}/annotate")
    guide = page.locator("#guide")
    expect(guide).to_have_attribute("open", "")
    expect(guide.locator(".an-guide-text p")).to_have_count(2)
    expect(guide.locator(".an-guide-text p").first).to_have_text("Say what the <b>body</b> does.")
    expect(guide.locator(".an-examples.good li")).to_contain_text("a person bows deeply")
    expect(guide.locator(".an-examples.bad li")).to_contain_text("says nothing")
    assert guide.locator("b").count() == 0
    # Closed once, it stays closed on the next visit.
    guide.locator("summary").click()
    # The toggle event (which remembers it) comes a moment after the click.
    wait_for_js(
        page,
        "() => Object.keys(localStorage).some(k => k.startsWith('ms-guide-closed:')"
        " && localStorage.getItem(k) === '1')",
    )
    page.reload()
    expect(page.locator("#guide")).not_to_have_attribute("open", "")


def test_admin_switches_the_task_strategy_and_annotators_get_tasks_by_it(
    live_server, page, app, session_factory
):
    from tests.utils.clips import add_clip

    make_user(session_factory, "admin", name="adele")
    _, annotator = make_user(session_factory, "annotator", name="anke")
    clip = add_clip(session_factory, app.state.settings, "walk", duration_s=3.0)
    sign_in(page, live_server, "adele")
    page.goto(f"{live_server}/admin")
    expect(page.locator("#strategy-state")).to_contain_text("The server's setting")
    expect(page.locator("#strategy-state")).to_contain_text("scored 0 of 1 rendered clips")
    expect(page.locator("#strategy-choice")).to_have_value("least-annotated")
    expect(page.locator("#strategy-floor")).to_be_disabled()
    page.select_option("#strategy-choice", "uncertain")
    expect(page.locator("#strategy-means")).to_contain_text("least sure of")
    page.fill("#strategy-floor", "-1")
    page.click("#strategy-form button[type=submit]")
    expect(page.locator("#strategy-error")).to_contain_text("whole number from 0 to 100")
    page.fill("#strategy-floor", "3")
    expect(page.locator("#draft-mode")).to_have_value("off")
    page.select_option("#draft-mode", "after-typing")
    page.click("#strategy-form button[type=submit]")
    expect(page.locator("#strategy-state")).to_contain_text("Set by adele")
    page.reload()
    expect(page.locator("#strategy-choice")).to_have_value("uncertain")
    expect(page.locator("#strategy-floor")).to_have_value("3")
    expect(page.locator("#draft-mode")).to_have_value("after-typing")
    shoot(page, "admin-task-strategy")

    task = httpx.get(f"{live_server}/api/v1/tasks/next", headers=annotator).json()
    assert task["clip_id"] == clip.id
    assert task["reason"].startswith("strategy uncertain: every clip first gets 3 sentences")
    assert task["draft_mode"] == "after-typing"
    page.select_option("#strategy-choice", "random")
    page.click("#strategy-form button[type=submit]")
    expect(page.locator("#strategy-state")).to_contain_text("Set by adele")
    task = httpx.get(f"{live_server}/api/v1/tasks/next", headers=annotator).json()
    assert task["reason"].startswith("strategy random")
    assert task["draft_mode"] == "after-typing"  # saving the strategy kept the draft mode


def test_admin_ends_a_users_browser_session(live_server, browser, page, session_factory):
    make_user(session_factory, "admin", name="ada")
    make_user(session_factory, "annotator", name="otto")
    otto_context = browser.new_context()
    otto = otto_context.new_page()
    try:
        sign_in(otto, live_server, "otto")
        otto.goto(f"{live_server}/annotate")
        assert otto.url.endswith("/annotate")

        sign_in(page, live_server, "ada")
        page.goto(f"{live_server}/admin")
        page.get_by_role("button", name="Browser sessions of otto").click()
        rows = page.locator("#sessions-table tbody tr")
        expect(rows).to_have_count(1)
        expect(rows.first).to_contain_text("active")
        expect(rows.first).to_contain_text("127.0.0.1")
        shoot(page, "admin-sessions")
        rows.first.get_by_role("button", name=re.compile("End the session")).click()
        expect(rows.first).to_contain_text("ended")

        otto.goto(f"{live_server}/annotate")
        assert "/login" in otto.url  # signed out at the next request
    finally:
        otto_context.close()
