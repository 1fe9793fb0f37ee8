from tests.utils import make_user
from tests.utils.browser import shoot, sign_in


def test_sign_in_shows_home_for_role(live_server, page, session_factory, database_url):
    user, _ = make_user(session_factory, "researcher", name="rita")
    page.goto(f"{live_server}/")
    assert "/login" in page.url
    shoot(page, "login")
    sign_in(page, live_server, "rita")
    assert page.locator("h1").inner_text() == "Welcome, rita"
    assert page.locator("nav >> text=Clips").is_visible()
    shoot(page, "home-researcher")


def test_sign_in_wrong_password_shows_error(live_server, page, session_factory):
    make_user(session_factory, "annotator", name="anna")
    page.goto(f"{live_server}/login")
    page.fill("#name", "anna")
    page.fill("#password", "wrong password")
    with page.expect_navigation():
        page.keyboard.press("Enter")
    assert page.locator("#login-error").inner_text() == "Wrong user name or password."


def test_sign_out_returns_to_login(live_server, page, session_factory):
    make_user(session_factory, "annotator", name="anne")
    sign_in(page, live_server, "anne")
    page.click("text=Sign out")
    page.wait_for_url(f"{live_server}/login")
    page.goto(f"{live_server}/")
    assert "/login" in page.url
