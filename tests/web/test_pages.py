"""Every page at 1366x768 and at a phone's 390x844: no horizontal scroll, no failed request (the
favicon included), the "?" overlay of the page's shortcuts, and a dark scheme when the system
asks for one. Screenshots of each land in test-output/screenshots/."""

from __future__ import annotations

from playwright.sync_api import expect

from app.users import service as user_service
from app.users.models import User
from tests.utils import add_annotation, make_user
from tests.utils.browser import shoot, sign_in, wait_for_js
from tests.utils.clips import add_clips

SIZES = {"desktop": (1366, 768), "phone": (390, 844)}


def _pages(clip_id: int) -> dict[str, str]:
    return {
        "home": "/",
        "annotate": "/annotate",
        "clips": "/clips",
        "segment": f"/clips/{clip_id}/segment",
        "review": "/review",
        "models": "/models",
        "describe": "/describe",
        "admin": "/admin",
    }


def test_every_page_fits_has_shortcut_help_no_failed_requests_and_dark_mode(
    live_server, browser, session_factory, settings, media
):
    admin, _ = make_user(session_factory, "admin", name="pat")
    (clip_id,) = add_clips(session_factory, settings, ["walk"], media=media)
    add_annotation(session_factory, clip_id, admin.id, "a person walks forward slowly", 1.0)
    _check_every_page(browser, live_server, clip_id)

    # Dark mode follows the system setting; the clips page's "/" goes to the search box and is
    # not typed into it.
    context = browser.new_context(viewport={"width": 1366, "height": 768}, color_scheme="dark")
    page = context.new_page()
    try:
        sign_in(page, live_server, "pat")
        for name in ("clips", "segment", "review"):
            page.goto(f"{live_server}{_pages(clip_id)[name]}")
            page.wait_for_load_state("networkidle")
            background = page.evaluate("getComputedStyle(document.body).backgroundColor")
            assert background == "rgb(18, 22, 29)", (name, background)
            shoot(page, f"page-{name}-dark")
        page.goto(f"{live_server}/clips")
        page.keyboard.press("/")
        expect(page.locator("#clip-q")).to_be_focused()
        expect(page.locator("#clip-q")).to_have_value("")
    finally:
        context.close()


def _check_every_page(browser, live_server, clip_id) -> None:
    """Each page is loaded once at the phone's size, checked, shot, then shot at 1366x768."""
    (phone_w, phone_h), (desk_w, desk_h) = SIZES["phone"], SIZES["desktop"]
    context = browser.new_context(viewport={"width": phone_w, "height": phone_h})
    page = context.new_page()
    failed: list[str] = []
    page.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
    page.on("pageerror", lambda e: failed.append(f"error {e}"))

    def shoot_both(name: str) -> None:
        shoot(page, f"page-{name}-phone")
        page.set_viewport_size({"width": desk_w, "height": desk_h})
        scroll = page.evaluate("document.documentElement.scrollWidth")
        assert scroll <= desk_w, f"{name} at {desk_w} px is {scroll} px wide"
        shoot(page, f"page-{name}-desktop")
        page.set_viewport_size({"width": phone_w, "height": phone_h})

    try:
        page.goto(f"{live_server}/login")
        shoot_both("login")
        sign_in(page, live_server, "pat")
        for name, path in _pages(clip_id).items():
            page.goto(f"{live_server}{path}")
            page.wait_for_load_state("networkidle")
            scroll = page.evaluate("document.documentElement.scrollWidth")
            assert scroll <= phone_w, f"{path} at {phone_w} px is {scroll} px wide"
            # "?" opens the page's shortcuts (with no field focused), Esc closes them.
            page.evaluate("document.activeElement && document.activeElement.blur()")
            page.keyboard.press("?")
            expect(page.locator("#help-overlay")).to_be_visible()
            page.keyboard.press("Escape")
            expect(page.locator("#help-overlay")).to_be_hidden()
            # Opened by its button and closed with Esc, Space does not open it again (issue 19
            # bug 6: the focus went back to the button).
            page.click("#help-open")
            expect(page.locator("#help-overlay")).to_be_visible()
            page.keyboard.press("Escape")
            expect(page.locator("#help-overlay")).to_be_hidden()
            wait_for_js(page, "document.activeElement.id !== 'help-open'")
            page.keyboard.press(" ")
            page.wait_for_timeout(100)
            expect(page.locator("#help-overlay")).to_be_hidden()
            if name == "home":  # every page the researcher may use has its card
                for tile in ("Annotate", "Clips", "Review", "Models", "Describe", "Admin"):
                    expect(page.locator(".tile h2", has_text=tile)).to_have_count(1)
            if name == "describe":  # the subject's placeholder fits its box on a phone
                fits = page.evaluate(
                    "(() => { const i = document.querySelector('#describe-subject');"
                    " const c = document.createElement('canvas').getContext('2d');"
                    " c.font = getComputedStyle(i).font;"
                    " const st = getComputedStyle(i);"
                    " const room = i.clientWidth - parseFloat(st.paddingLeft)"
                    " - parseFloat(st.paddingRight);"
                    " return c.measureText(i.placeholder).width <= room; })()"
                )
                assert fits, "the Describe subject placeholder is cut"
            if name == "models":  # no run yet: no empty "Run :" progress bar
                expect(page.locator("#run-progress")).to_be_hidden()
            shoot_both(name)
        assert failed == [], failed
    finally:
        context.close()


def test_deactivated_user_is_told_why_at_sign_in(live_server, page, session_factory):
    user, _ = make_user(session_factory, "annotator", name="gone")
    with session_factory() as session:
        user_service.update(session=session, user=session.get(User, user.id), is_active=False)
    sign_in(page, live_server, "gone")
    expect(page.locator("#login-error")).to_have_text(
        "This account is deactivated. Ask an admin to reactivate it."
    )
    page.fill("#password", "a wrong password")
    with page.expect_navigation():
        page.keyboard.press("Enter")
    expect(page.locator("#login-error")).to_have_text("Wrong user name or password.")


def test_an_unknown_page_is_an_html_404_with_navigation_and_the_api_keeps_json(
    live_server, browser, client, session_factory
):
    """Issue 19, bug 7: unknown URLs showed raw JSON, 980 px wide on a phone."""
    make_user(session_factory, "annotator", name="nia")
    context = browser.new_context(viewport={"width": 390, "height": 844})
    page = context.new_page()
    try:
        response = page.goto(f"{live_server}/no-such-page")
        assert response is not None and response.status == 404
        expect(page.locator("h1")).to_have_text("Page not found")
        expect(page.locator("main")).to_contain_text("/no-such-page")
        expect(page.get_by_role("link", name="sign in")).to_be_visible()
        sign_in(page, live_server, "nia")
        page.goto(f"{live_server}/clips/12345/nothing-here")
        expect(page.locator("h1")).to_have_text("Page not found")
        expect(page.locator("nav")).to_contain_text("Annotate")  # the signed-in navigation
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        shoot(page, "not-found-phone")
    finally:
        context.close()
    # The API (and anything not asking for HTML) keeps the JSON body.
    html = {"Accept": "text/html,application/xhtml+xml"}
    assert client.get("/api/v1/no-such-route", headers=html).json() == {"detail": "Not Found"}
    plain = client.get("/no-such-page")
    assert plain.status_code == 404 and plain.json() == {"detail": "Not Found"}
    page_404 = client.get("/no-such-page", headers=html)
    assert page_404.status_code == 404 and "text/html" in page_404.headers["content-type"]


def test_the_home_page_shows_the_path_and_names_the_next_step(
    live_server, page, session_factory, settings
):
    """Issue 19 item 13: upload -> annotate -> pair -> train -> describe, with what is done and
    what is next (pairing is the step people miss)."""
    from app.annotation.models import Annotation, Segment
    from app.training.models import ModelVersion

    researcher, _ = make_user(session_factory, "researcher", name="rex")
    make_user(session_factory, "annotator", name="ann")
    sign_in(page, live_server, "rex")

    def next_step():
        page.goto(f"{live_server}/")
        return page.locator(".step.next a").inner_text()

    assert next_step() == "Upload clips"
    (clip_id,) = add_clips(session_factory, settings, ["walk"])
    assert next_step() == "Annotate"
    expect(page.locator('.step[data-step="1"]')).to_contain_text("1 clip")
    add_annotation(session_factory, clip_id, researcher.id, "a person walks forward")
    assert next_step() == "Pair sentences with segments"
    expect(page.locator(".step.next")).to_contain_text("linked to a segment")
    with session_factory() as session:
        annotations = session.query(Annotation).all()
        session.add(Segment(clip_id=clip_id, start_frame=0, end_frame=30, annotations=annotations))
        session.commit()
    assert next_step() == "Train"
    with session_factory() as session:
        session.add(ModelVersion(path="m.msm", sha256="0" * 64, n_symbols=1, is_active=True))
        session.commit()
    assert next_step() == "Describe"
    expect(page.locator(".step.done")).to_have_count(4)
    shoot(page, "home-first-steps")
