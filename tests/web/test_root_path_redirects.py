"""Redirects and links under a proxy's prefix, in process: the request's scope carries the
root path as uvicorn's ``--root-path`` gives it (``path`` includes it, ``root_path`` names it).

Sign-in's ``next`` is the path the browser asked for; it is followed only when it stays on this
site and under the prefix, so the open-redirect protection holds with and without one.
"""

from __future__ import annotations

import re
from urllib.parse import urlsplit

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.annotation.models import Segment
from app.clips import service as clip_service
from app.demo.synthetic import make_clip
from tests.utils import make_user

PASSWORD = "correct horse battery"


@pytest.fixture(params=["", "/ms"], ids=["site-root", "prefix"])
def root(request) -> str:
    return request.param


@pytest.fixture()
def proxied(app, root):
    with TestClient(app, root_path=root, follow_redirects=False) as client:
        yield client


def _sign_in(client: TestClient, root: str, next_path: str | None = None):
    data = {"name": "pat", "password": PASSWORD}
    if next_path is not None:
        data["next"] = next_path
    return client.post(f"{root}/login", data=data)


SAFE = ["/", "/clips", "/clips?q=a%20b&flagged=true", "/review?annotator=x#top", ""]
UNSAFE = [
    "https://evil.example/",
    "//evil.example/",
    "/\\evil.example",
    "/\\/evil.example",
    "javascript:alert(1)",
    "evil.example",
    "/clips/../../evil",
    "/%2e%2e/evil",
    "/clips/%2E%2E/%2e%2e/evil",
    "/x\ty",
    "/x\r\nLocation: //evil.example",
    "/x y",
]


@pytest.mark.parametrize("target", SAFE)
def test_sign_in_goes_on_to_a_path_under_the_root(proxied, root, session_factory, target):
    make_user(session_factory, "admin", name="pat")
    response = _sign_in(proxied, root, f"{root}{target}" if target else None)
    assert response.status_code == 303
    assert response.headers["location"] == f"{root}{target or '/'}"


@pytest.mark.parametrize("target", UNSAFE)
def test_sign_in_never_goes_to_another_site_or_out_of_the_root(
    proxied, root, session_factory, target
):
    make_user(session_factory, "admin", name="pat")
    # Both as given and with the prefix in front (a path under the root that climbs out of it).
    for candidate in {target, f"{root}{target}"}:
        response = _sign_in(proxied, root, candidate)
        assert response.status_code == 303, candidate
        assert response.headers["location"] == f"{root}/", candidate
        # Signed in already, GET /login?next= follows the same rule.
        again = proxied.get(f"{root}/login", params={"next": candidate})
        assert again.status_code == 303
        assert again.headers["location"] == f"{root}/", candidate


def test_a_path_outside_the_prefix_is_not_followed(app, session_factory):
    make_user(session_factory, "admin", name="pat")
    with TestClient(app, root_path="/ms", follow_redirects=False) as client:
        for outside in ("/clips", "/msx/clips", "/other/ms/clips"):
            response = _sign_in(client, "/ms", outside)
            assert response.headers["location"] == "/ms/", outside
        assert _sign_in(client, "/ms", "/ms").headers["location"] == "/ms"


def test_pages_redirects_and_links_carry_the_root(proxied, root, session_factory, settings):
    admin, _ = make_user(session_factory, "admin", name="pat")
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename="walk.bvh",
            data=make_clip("walk", rng=np.random.default_rng(1)).encode(),
            uploaded_by=None,
        )
        segment = Segment(clip_id=clip.id, start_frame=0, end_frame=10)
        session.add(segment)
        session.commit()
        clip_id, segment_id = clip.id, segment.id

    # Signed out: to sign-in under the root, carrying the page asked for (root included).
    response = proxied.get(f"{root}/review", params={"status": "pending"})
    assert response.status_code == 303
    assert response.headers["location"] == f"{root}/login?next={root}/review%3Fstatus%3Dpending"
    login = proxied.get(f"{root}/login", params={"next": f"{root}/review"}).text
    assert f'action="{root}/login"' in login
    assert f'name="next" value="{root}/review"' in login
    assert f'<meta name="root-path" content="{root}">' in login

    assert _sign_in(proxied, root).headers["location"] == f"{root}/"
    home = proxied.get(f"{root}/").text
    links = set(re.findall(r'(?:href|src|action)="([^"#]*)"', home))
    assert {f"{root}/clips", f"{root}/admin", f"{root}/logout", f"{root}/"} <= links
    # url_for writes the static files' URLs in full (http://testserver/ms/static/...).
    assert all(urlsplit(link).path.startswith(f"{root}/") for link in links), links
    admin_page = proxied.get(f"{root}/admin").text
    assert f'href="{root}/api/v1/export/dataset.zip"' in admin_page
    describe = proxied.get(f"{root}/describe").text
    assert f'data-clip-bvh-url="{root}/api/v1/clips/{{clip_id}}/bvh"' in describe
    docs = proxied.get(f"{root}/docs").text
    assert f'data-openapi-url="{root}/openapi.json"' in docs
    assert f'src="{root}/static/js/swagger-init.js"' in docs

    opened = proxied.get(f"{root}/describe/segments/{segment_id}")
    assert opened.status_code == 303
    assert opened.headers["location"] == f"{root}/clips/{clip_id}/segment#segment-{segment_id}"

    csrf = re.search(r'name="csrf-token" content="([^"]+)"', home)
    assert csrf is not None
    out = proxied.post(f"{root}/logout", data={"csrf_token": csrf.group(1)})
    assert out.status_code == 303
    assert out.headers["location"] == f"{root}/login"
