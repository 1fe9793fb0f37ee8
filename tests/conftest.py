"""Shared fixtures: where the real motion capture lives, and a fixed, printed random seed."""

from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

# Before the app is imported: the thousands of test accounts get argon2's cheapest parameters
# (tests/security/test_text_and_accounts.py checks the real ones; servers started with a clean
# environment use them too).
os.environ["MOTIONSCRIBE_INSECURE_CHEAP_PASSWORD_HASHES"] = "1"

from tests.utils import REPO_ROOT, free_port
from tests.utils.browser import CHROMIUM, CHROMIUM_ARGS
from tests.utils.databases import (
    POSTGRES_URL_ENV,
    drop_postgres_database,
    empty_all_tables,
    fresh_postgres_database,
    postgres_admin_url,
)

SHARED_DATA_ENV = "MOTIONSCRIBE_SHARED_DATA"


def shared_data_dir() -> Path | None:
    """The real data folder: $MOTIONSCRIBE_SHARED_DATA, else ../shared/data from the repo root."""
    configured = os.environ.get(SHARED_DATA_ENV)
    path = Path(configured) if configured else REPO_ROOT.parent / "shared" / "data"
    return path if path.is_dir() else None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path to ../shared/data. Skipped locally when absent; in CI (CI=true) absence fails."""
    path = shared_data_dir()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail(f"real data not found: set {SHARED_DATA_ENV} or place ../shared/data")
        pytest.skip(f"real data not found (set {SHARED_DATA_ENV})")
    return path


@pytest.fixture()
def rng() -> np.random.Generator:
    seed = 20261214
    print(f"random seed: {seed}")
    return np.random.default_rng(seed)


# --- databases: every API test runs on SQLite and on a real PostgreSQL --------------------------


@pytest.fixture(scope="session", params=["sqlite", "postgresql"])
def database_url(request, tmp_path_factory):
    """A migrated, empty database URL per backend. PostgreSQL is required in CI."""
    from app.migrate import upgrade

    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path_factory.mktemp('db') / 'test.db'}"
        upgrade(url)
        yield url
        return
    url = fresh_postgres_database()
    if url is None:
        if os.environ.get("CI"):
            pytest.fail(
                f"PostgreSQL not reachable at {postgres_admin_url()} (set {POSTGRES_URL_ENV})"
            )
        pytest.skip(f"PostgreSQL not reachable at {postgres_admin_url()}")
    upgrade(url)
    yield url
    drop_postgres_database(url)


@pytest.fixture()
def settings(database_url, tmp_path):
    from app.config import Settings

    return Settings(
        data_dir=tmp_path / "data",
        database_url=database_url,
        # TestClient's host, beside the loopback names a real client sends.
        allowed_hosts=["testserver", "localhost", "127.0.0.1", "::1"],
        annotations_per_minute=10_000,
        login_per_minute=10_000,
    )


@pytest.fixture()
def app(settings):
    from app.main import close_app, create_app

    application = create_app(settings, migrate=False)
    empty_all_tables(application.state.engine)
    yield application
    close_app(application)


@pytest.fixture()
def client(app):
    from fastapi.testclient import TestClient

    with TestClient(app) as test_client:
        yield test_client


@pytest.fixture()
def session_factory(app):
    return app.state.session_factory


# --- browser tests: a live server and Debian's headless Chromium (see tests/web/conftest.py) ----


@pytest.fixture()
def live_server(app):
    """The test app served by uvicorn in a thread; yields its base URL."""
    import uvicorn

    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="off")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started:
        if time.monotonic() > deadline:
            raise RuntimeError("live server did not start")
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(timeout=10)


@pytest.fixture(scope="session")
def browser():
    if not shutil.which(CHROMIUM) and not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"Chromium not found at {CHROMIUM}")
        pytest.skip(f"Chromium not found at {CHROMIUM}")
    from playwright.sync_api import expect, sync_playwright

    # The suite runs a worker per core beside the servers it starts: on a busy 2-core machine a
    # page can take longer than Playwright's 5 s default to settle, which is not a failure.
    expect.set_options(timeout=15_000)
    with sync_playwright() as playwright:
        instance = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield instance
        instance.close()


# Every page test doubles as a check of the Content-Security-Policy: Chromium reports each
# inline script or style it blocked as a securitypolicyviolation event, collected here.
_RECORD_CSP_VIOLATIONS = (
    "document.addEventListener('securitypolicyviolation', e => console.error("
    "'CSP violation: ' + e.violatedDirective + ' ' + e.blockedURI + ' ' + e.sourceFile));"
)


@pytest.fixture()
def page(browser):
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    context.add_init_script(_RECORD_CSP_VIOLATIONS)
    tab = context.new_page()
    violations: list[str] = []
    tab.on("console", lambda m: violations.append(m.text) if "CSP violation" in m.text else None)
    yield tab
    context.close()
    assert violations == [], f"the page broke its Content-Security-Policy: {violations}"
