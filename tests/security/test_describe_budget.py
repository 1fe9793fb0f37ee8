"""What describe may cost is bounded: one at a time per user, bytes counted before the body
is read, a time limit, and nothing left running when the client goes away.

Uploads were buffered before the 2-slot limit (10 concurrent 190 MB describes from one
annotator took the server to 2.8 GB), one user could hold both slots, and two timeline describes
of a 30k-frame clip took 152-195 s each and went on ~70 s after the client left. Now a describe
holds this process's budget (one request a user, a few at once, its upload's bytes) from before
its body is read; it stops at MOTIONSCRIBE_DESCRIBE_TIMEOUT_S with a 503, and when its client
goes away.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from app.demo.synthetic import make_clip
from app.ratelimit import DescribeBudget
from tests.utils import make_user
from tests.utils.asgi import call
from tests.utils.training import build_dataset, train

BOUNDARY = "describe-boundary"


def multipart(data: bytes, **fields: str) -> bytes:
    parts = [
        f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n{value}\r\n'.encode()
        for name, value in fields.items()
    ]
    parts.append(
        f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="file"; filename="c.bvh"\r\n'
        "Content-Type: application/octet-stream\r\n\r\n".encode()
        + data
        + b"\r\n"
    )
    return b"".join(parts) + f"--{BOUNDARY}--\r\n".encode()


def _headers(token_headers: dict[str, str], body: bytes) -> dict[str, str]:
    return {
        **token_headers,
        "content-type": f"multipart/form-data; boundary={BOUNDARY}",
        "content-length": str(len(body)),
    }


def test_one_describe_a_user_and_nothing_read_for_the_second(app, session_factory, rng):
    annotator, headers = make_user(session_factory, "annotator")
    body = multipart(make_clip("walk", rng=rng).encode())
    with app.state.describe_budget.hold(user_id=annotator.id, n_bytes=len(body)):
        status, pulled = call(app, "POST", "/api/v1/describe", _headers(headers, body), body=body)
    assert (status, pulled) == (429, 0)
    # Someone else may (here: no model yet, so 409, after reading the upload).
    _, others = make_user(session_factory, "annotator")
    assert call(app, "POST", "/api/v1/describe", _headers(others, body), body=body)[0] == 409
    assert app.state.describe_budget.held == (0, 0)


def test_the_process_byte_budget_is_counted_before_the_body(app, session_factory, rng):
    _, headers = make_user(session_factory, "annotator")
    body = multipart(make_clip("walk", rng=rng).encode())
    app.state.describe_budget = DescribeBudget(slots=4, max_bytes=len(body) + 100)
    with app.state.describe_budget.hold(user_id=-1, n_bytes=200):  # another upload being read
        status, pulled = call(app, "POST", "/api/v1/describe", _headers(headers, body), body=body)
    assert (status, pulled) == (503, 0)
    app.state.describe_budget = DescribeBudget(slots=4, max_bytes=len(body) - 1)
    status, pulled = call(app, "POST", "/api/v1/describe", _headers(headers, body), body=body)
    assert (status, pulled) == (413, 0)  # would never fit


def test_a_chunked_upload_counts_as_the_most_it_may_send(app, session_factory, settings, rng):
    _, headers = make_user(session_factory, "annotator")
    body = multipart(make_clip("walk", rng=rng).encode())
    app.state.describe_budget = DescribeBudget(slots=4, max_bytes=settings.upload_max_bytes)
    chunked = {k: v for k, v in _headers(headers, body).items() if k != "content-length"}
    status, pulled = call(app, "POST", "/api/v1/describe", chunked, body=body)
    assert (status, pulled) == (413, 0)


@pytest.mark.slow
def test_a_describe_past_its_time_limit_is_a_503(client, app, session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    train(session_factory, settings)
    _, headers = make_user(session_factory, "researcher")
    app.state.settings = settings.model_copy(update={"describe_timeout_s": 1e-6})
    data = make_clip("walk", rng=rng, duration_s=2.0).encode()
    response = client.post(
        "/api/v1/describe", files={"file": ("walk.bvh", data)}, data={"timeline": "true"},
        headers=headers,
    )  # fmt: skip
    assert response.status_code == 503, response.text
    assert "longer than 1e-06 s" in response.json()["detail"]
    assert response.headers["retry-after"] == "1"
    assert app.state.describe_budget.held == (0, 0)


def _long_clip(rng: np.random.Generator, n_pieces: int) -> bytes:
    """Walks, squats and waves in turn: a timeline with many pieces to recognise."""
    from app.demo.synthetic import make_motion
    from app.motion.bvh import Motion, write_bvh

    parts = [
        make_motion(("walk", "squat", "wave")[i % 3], rng=rng, duration_s=2.0)
        for i in range(n_pieces)
    ]
    first = parts[0]
    frames = np.concatenate([p.frames for p in parts])
    motion = Motion(first.joints, first.frame_time, frames, first.channel_offsets)
    return write_bvh(motion, precision=7).encode()


@pytest.mark.slow
def test_a_describe_stops_when_its_client_goes_away(live_server, app, session_factory, settings):
    rng = np.random.default_rng(3)
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    train(session_factory, settings)
    _, headers = make_user(session_factory, "researcher")
    # 580 pieces of 2 s: 19 min 20 s, just inside the 20-minute clip limit, so the describe
    # takes over a second even on an idle, fast machine (300 pieces took 0.76 s on one).
    body = multipart(_long_clip(rng, 580), timeline="true")
    port = int(live_server.rsplit(":", 1)[1])
    head = (
        f"POST /api/v1/describe HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        f"Authorization: {headers['Authorization']}\r\n"
        f"Content-Type: multipart/form-data; boundary={BOUNDARY}\r\n"
        f"Content-Length: {len(body)}\r\n\r\n"
    ).encode()

    def held() -> int:
        return app.state.describe_budget.held[0]

    # Undisturbed, the describe takes this long:
    started = time.monotonic()
    with socket.create_connection(("127.0.0.1", port), timeout=120) as connection:
        connection.sendall(head + body)
        assert connection.recv(64).startswith(b"HTTP/1.1 200")
    whole = time.monotonic() - started
    assert whole > 1.0, f"the clip describes in {whole:.2f} s: too quick to test"
    # The same, the client leaving as soon as it has sent the upload:
    with socket.create_connection(("127.0.0.1", port), timeout=120) as connection:
        connection.sendall(head + body)
        deadline = time.monotonic() + 30
        while held() == 0:
            assert time.monotonic() < deadline, "the describe never started"
            time.sleep(0.01)
    left = time.monotonic()
    while held() > 0:
        assert time.monotonic() - left < whole, "the describe went on after its client left"
        time.sleep(0.01)
    stopped_after = time.monotonic() - left
    print(f"undisturbed {whole:.2f} s; stopped {stopped_after:.2f} s after the client left")
    assert stopped_after < whole / 2, (stopped_after, whole)
