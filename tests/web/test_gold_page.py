"""Gold clips in Chromium: an admin marks one on the Admin page, a new
annotator's first task is on it and says how their sentence compares, and the Admin page charts
every annotator's agreement with the gold sentences."""

from __future__ import annotations

from playwright.sync_api import expect
from sqlalchemy import update

from app.annotation.models import Annotation
from tests.utils import add_annotation, make_user
from tests.utils.browser import shoot, sign_in
from tests.utils.clips import add_clips


def test_admin_marks_gold_and_a_new_annotator_qualifies_on_it(
    live_server, browser, session_factory, settings
):
    make_user(session_factory, "admin", name="ada")
    expert, _ = make_user(session_factory, "annotator", name="eve")
    make_user(session_factory, "annotator", name="nat")
    vouched, plain = add_clips(session_factory, settings, ["walk", "wave"])
    add_annotation(session_factory, vouched, expert.id, "a person walks forward with long steps")
    admin = browser.new_context()
    page = admin.new_page()
    sign_in(page, live_server, "ada")
    page.goto(f"{live_server}/admin")
    page.fill("#gold-clip", str(vouched))
    page.click("#gold-mark")
    expect(page.locator("#gold-error")).to_contain_text("no approved sentence")
    with session_factory() as session:
        session.execute(update(Annotation).values(status="approved"))
        session.commit()
    page.click("#gold-mark")
    expect(page.locator("#gold-clips")).to_contain_text("1 reference sentence")

    annotator = browser.new_context()
    nat = annotator.new_page()
    sign_in(nat, live_server, "nat")
    nat.goto(f"{live_server}/annotate")
    expect(nat.locator("#annotate")).to_have_attribute("data-busy", "false")
    assert nat.locator("#annotate").get_attribute("data-task").startswith(f"{vouched}@")
    nat.locator("#sentence").fill("a person walks forward slowly")
    nat.keyboard.press("Enter")
    feedback = nat.locator("#gold-feedback")
    expect(feedback).to_contain_text("Gold task: your sentence shares")
    expect(feedback).to_contain_text("“a person walks forward with long steps”")
    shoot(nat, "annotate-gold-feedback")
    annotator.close()

    page.reload()
    row = page.locator('#quality-table tr[data-annotator="nat"]')
    expect(row).to_contain_text("1")
    expect(page.locator("#quality-chart svg.quality-chart .bar")).to_have_count(1)
    shoot(page, "admin-gold")
    admin.close()
    assert plain
