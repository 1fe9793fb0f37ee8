"""Roles in the browser: pages above a user's role answer 403 with a page, the nav hides them."""

from __future__ import annotations

from playwright.sync_api import expect

from tests.utils import make_user
from tests.utils.browser import sign_in

RESEARCHER_PAGES = ("/clips", "/models", "/clips/1/segment", "/review")
ADMIN_PAGES = ("/admin",)
NAV_LINKS = ("Annotate", "Clips", "Models", "Review", "Describe", "Admin")


def _nav(page) -> list[str]:
    return [t.strip() for t in page.locator("header nav a").all_inner_texts()]


def test_annotator_cannot_reach_researcher_or_admin_pages(live_server, page, session_factory):
    make_user(session_factory, "annotator", name="anton")
    sign_in(page, live_server, "anton")
    assert _nav(page) == ["Annotate", "Describe"]
    for path in (*RESEARCHER_PAGES, *ADMIN_PAGES):
        response = page.goto(f"{live_server}{path}")
        assert response.status == 403, path
        expect(page.locator("h1")).to_have_text("Not allowed")
        needed = "admin" if path in ADMIN_PAGES else "researcher"
        expect(page.locator("main")).to_contain_text(f"needs the {needed} role")
        assert _nav(page) == ["Annotate", "Describe"], path
    response = page.goto(f"{live_server}/describe")
    assert response.status == 200
    expect(page.locator("h1")).to_have_text("Describe a motion")


def test_nav_and_pages_follow_the_role(live_server, page, session_factory):
    for path in ("/models", "/describe", "/admin"):  # signed out: sign in first, then back
        page.goto(f"{live_server}{path}")
        assert page.url == f"{live_server}/login?next={path}"
    make_user(session_factory, "researcher", name="resi")
    make_user(session_factory, "admin", name="adam")
    sign_in(page, live_server, "resi")
    assert _nav(page) == ["Annotate", "Clips", "Models", "Review", "Describe"]
    assert page.goto(f"{live_server}/models").status == 200
    expect(page.locator("h1")).to_have_text("Models")
    assert page.goto(f"{live_server}/admin").status == 403
    expect(page.locator("main")).to_contain_text("needs the admin role")
    page.context.clear_cookies()
    sign_in(page, live_server, "adam")
    assert _nav(page) == list(NAV_LINKS)
    assert page.goto(f"{live_server}/admin").status == 200
    expect(page.locator("h1")).to_have_text("Admin")
