"""Admin page in Chromium: dataset statistics with charts, users and roles, API tokens, export."""

from __future__ import annotations

import re

import httpx
from playwright.sync_api import expect

from app.annotation.models import Annotation
from app.clips.models import Clip
from app.users.models import User
from tests.utils import make_user
from tests.web.conftest import shoot, sign_in
from tests.web.test_models_page import build_training_data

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
    shoot(page, "admin")

    # Create a user from the keyboard; a bad name is refused next to the field.
    page.fill("#new-name", "<b>mal</b>")
    page.keyboard.press("Enter")
    expect(page.locator("#new-name-error")).to_contain_text("letters, digits")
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

    # Change her role, then deactivate her.
    row.locator("select.role-select").select_option("admin")
    expect(page.locator("#toast")).to_contain_text("rosa is now admin")
    row.get_by_role("button", name="Deactivate rosa").click()
    expect(row.locator(".badge")).to_have_text("deactivated")
    with session_factory() as session:
        rosa = session.get(User, rosa_id)
        assert (rosa.role, rosa.is_active) == ("admin", False)

    # The last active admin cannot demote themselves: the error sits in their row.
    ada_row = page.locator(f"#user-{admin.id}")
    ada_row.locator("select.role-select").select_option("annotator")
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
