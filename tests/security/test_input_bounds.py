"""Out-of-range numbers are a 422 or 404 with a message, never a 500. Found: any integer
>= 2**63 in an id path, ``offset`` or ``annotation_ids``
was a 500 (OverflowError in the SQLite driver; on PostgreSQL anything past 32 bits fails the
INTEGER bind cast), and so were ``start_s``/``end_s`` = 1e308 (OverflowError turning seconds
into frames). Each is now a 422 or 404 with a message."""

from __future__ import annotations

import pytest

from tests.utils import make_user
from tests.utils.clips import add_clip

HUGE = 2**63
HUGE_32 = 2**31


def _is_clear_4xx(response, *statuses):
    assert response.status_code in statuses, (response.status_code, response.text)
    body = response.json()
    assert isinstance(body["detail"], str) and body["detail"], body


@pytest.mark.parametrize("value", [HUGE, HUGE_32, -HUGE])
@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("GET", "/api/v1/clips/{n}"),
        ("DELETE", "/api/v1/clips/{n}"),
        ("GET", "/api/v1/annotations/{n}"),
        ("GET", "/api/v1/segments/{n}"),
        ("GET", "/api/v1/users/{n}/tokens"),
        ("GET", "/api/v1/training-runs/{n}"),
        ("GET", "/api/v1/clips?offset={n}"),
        ("GET", "/api/v1/users?offset={n}"),
    ],
)
def test_out_of_range_integers_in_paths_and_queries(client, session_factory, method, path, value):
    _, headers = make_user(session_factory, "admin", password=None)
    response = client.request(method, path.format(n=value), headers=headers)
    _is_clear_4xx(response, 404, 422)


def test_out_of_range_numbers_in_bodies(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    _, headers = make_user(session_factory, "admin", password=None)
    segments = f"/api/v1/clips/{clip.id}/segments"
    for body in [
        {"start_s": 0, "end_s": 1, "annotation_ids": [HUGE]},
        {"start_s": 0, "end_s": 1, "annotation_ids": [HUGE_32]},
        {"start_s": 1e308, "end_s": 1e308},
        {"start_s": 0, "end_s": 1e308},
        {"start_s": -1e308, "end_s": 1},
    ]:
        _is_clear_4xx(client.post(segments, json=body, headers=headers), 404, 422)
    for raw in [b'{"start_s": 0, "end_s": Infinity}', b'{"start_s": NaN, "end_s": 1}']:
        response = client.post(
            segments, content=raw, headers={**headers, "content-type": "application/json"}
        )
        _is_clear_4xx(response, 400, 422)
    annotations = f"/api/v1/clips/{clip.id}/annotations"
    sentence = {"subject": "a person", "sentence": "A person walks forward slowly."}
    for time_s in [1e308, -1e308]:
        response = client.post(annotations, json={**sentence, "time_s": time_s}, headers=headers)
        _is_clear_4xx(response, 422)
    skip = client.post("/api/v1/tasks/skip", json={"clip_id": HUGE, "time_s": 0}, headers=headers)
    _is_clear_4xx(skip, 404, 422)
