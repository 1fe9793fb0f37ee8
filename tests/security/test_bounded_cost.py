"""What one request may cost is bounded. Found unbounded: a 5.6 MB BVH of 100,000 flat joints
cost ~20 s of CPU per request (any role may describe, no rate limit); a 50 MB JSON body was
buffered whole.

The BVH limits stop the reader at the line that passes them, before the skeleton is built; the
describe calls are counted per user and limited in number at once; JSON bodies stop at 1 MiB.
Timings are in bench/bench_security.py (docs/security.md), not asserted here.
"""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.motion.bvh import BVHParseError, parse_bvh
from tests.utils import make_user
from tests.utils.training import build_dataset, train


def flat_joints_bvh(n_joints: int, n_frames: int = 2) -> bytes:
    """A root with ``n_joints`` children, each with an End Site: the attack's file."""
    lines = ["HIERARCHY", "ROOT Hips", "{", "  OFFSET 0 0 0"]
    lines.append("  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
    for i in range(n_joints):
        lines += [f"  JOINT j{i}", "  {", "    OFFSET 0 1 0"]
        lines += ["    CHANNELS 3 Zrotation Xrotation Yrotation"]
        lines += ["    End Site", "    {", "      OFFSET 0 1 0", "    }", "  }"]
    lines += ["}", "MOTION", f"Frames: {n_frames}", "Frame Time: 0.033333"]
    row = " ".join(["0"] * (6 + 3 * n_joints))
    lines += [row] * n_frames
    return ("\n".join(lines) + "\n").encode()


def _upload(client, headers, path, data, **fields):
    return client.post(
        path,
        headers=headers,
        files={"file": ("big.bvh", data, "application/octet-stream")},
        data={k: str(v) for k, v in fields.items()},
    )


def test_100k_joint_upload_refused_while_parsing(client, session_factory, settings):
    _, headers = make_user(session_factory, "researcher", password=None)
    response = _upload(client, headers, "/api/v1/clips", flat_joints_bvh(100_000))
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert "more than 1000 joints" in detail  # the default limit
    # Stopped at the joint that passed the limit: each joint takes 9 lines.
    line = int(detail.split("line ")[1].split(":")[0])
    assert line < 10 * 1000
    with session_factory() as session:
        assert session.query(Clip).count() == 0
    assert not list(settings.media_dir.rglob("*.bvh"))


@pytest.mark.parametrize(
    ("limit", "fragment"),
    [
        ({"max_joints": 10}, "more than 10 joints"),
        ({"max_channels": 20}, "more than 20 channels"),
        ({"max_values": 100}, "over the limit of 100"),
    ],
)
def test_bvh_limits_are_checked_while_parsing(limit, fragment):
    from app.motion.bvh import BVHLimits

    limits = BVHLimits(**limit)
    with pytest.raises(BVHParseError, match=fragment):
        parse_bvh(flat_joints_bvh(50, n_frames=5), limits)
    parse_bvh(flat_joints_bvh(2, n_frames=5), limits)  # small files pass


def test_bvh_limits_are_configurable(app, settings, session_factory):
    app.state.settings = settings.model_copy(update={"bvh_max_joints": 5})
    assert app.state.settings.bvh_max_joints == 5
    _, headers = make_user(session_factory, "researcher", password=None)
    with TestClient(app) as client:
        response = _upload(client, headers, "/api/v1/clips", flat_joints_bvh(10))
    assert response.status_code == 422 and "more than 5 joints" in response.json()["detail"]


@pytest.mark.slow
def test_describe_is_bounded(app, settings, session_factory, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    train(session_factory, settings)
    app.state.settings = settings.model_copy(
        update={"describe_per_minute": 6, "describe_concurrency": 1}
    )
    from app.ratelimit import DescribeBudget

    app.state.describe_budget = DescribeBudget(slots=1, max_bytes=settings.describe_budget_bytes)
    _, headers = make_user(session_factory, "annotator", password=None)
    clip = make_clip("walk", rng=np.random.default_rng(5), duration_s=2.0).encode()
    with TestClient(app) as client:
        # 1. The attack's file: refused by the reader, before any describing.
        huge = _upload(client, headers, "/api/v1/describe", flat_joints_bvh(100_000))
        assert huge.status_code == 422 and "joints" in huge.json()["detail"], huge.text
        # 2. Times that overflow frame arithmetic: a message, not a 500.
        for fields in [{"start_s": 1e308}, {"end_s": "1e308"}, {"start_s": "inf"}]:
            far = _upload(client, headers, "/api/v1/describe", clip, **fields)
            assert far.status_code == 422, (fields, far.text)
        # 3. A slot held by a running describe: the next caller is told to come back.
        with app.state.describe_budget.hold(user_id=-1, n_bytes=0):  # someone else's
            busy = _upload(client, headers, "/api/v1/describe", clip)
        assert busy.status_code == 429 and busy.headers["retry-after"] == "1", busy.text
        # 4. The per-user rate limit: 6 a minute, and the 5 calls above counted.
        described = _upload(client, headers, "/api/v1/describe", clip)
        assert described.status_code == 200, described.text
        refused = _upload(client, headers, "/api/v1/describe", clip)
        assert refused.status_code == 429, refused.text
        assert "too many describe requests" in refused.json()["detail"]
        assert int(refused.headers["retry-after"]) >= 1


def test_json_body_over_limit_is_413(client, session_factory, settings):
    _, headers = make_user(session_factory, "admin", password=None)
    big = b'{"name": "' + b"x" * (settings.json_body_max_bytes + 10) + b'", "role": "annotator"}'
    json_headers = {**headers, "content-type": "application/json"}
    declared = client.post("/api/v1/users", content=big, headers=json_headers)
    assert declared.status_code == 413, declared.text
    assert "larger than the limit of 1048576 bytes" in declared.json()["detail"]

    def chunks():  # no Content-Length: the limit holds while the body arrives
        for i in range(0, len(big), 65536):
            yield big[i : i + 65536]

    streamed = client.post("/api/v1/users", content=chunks(), headers=json_headers)
    assert streamed.status_code == 413
    # Small bodies pass untouched.
    ok = client.post("/api/v1/users", json={"name": "fine", "role": "annotator"}, headers=headers)
    assert ok.status_code == 201, ok.text


def _declaring(n_frames: int, frame_time: float) -> bytes:
    """A small file whose motion header declares ``n_frames`` of ``frame_time`` s (two rows)."""
    head = flat_joints_bvh(2, n_frames=2).decode().replace("Frames: 2", f"Frames: {n_frames}")
    return head.replace("Frame Time: 0.033333", f"Frame Time: {frame_time}").encode()


@pytest.mark.parametrize(
    ("n_frames", "frame_time", "fragment"),
    [
        (370_000, 1 / 30, "over the limit of 144000 frames"),  # issue 17, attack 11: 3.4 h
        (13_000, 0.1, "last 1300 s, over the limit of 1200 s"),
    ],
)
def test_clip_length_is_refused_at_the_motion_header(
    client, session_factory, settings, n_frames, frame_time, fragment
):
    _, headers = make_user(session_factory, "researcher", password=None)
    for path in ("/api/v1/clips", "/api/v1/describe"):
        response = _upload(client, headers, path, _declaring(n_frames, frame_time))
        assert response.status_code == 422, response.text
        assert fragment in response.json()["detail"] and "line " in response.json()["detail"]
    with session_factory() as session:
        assert session.query(Clip).count() == 0
    assert not list(settings.media_dir.rglob("*.bvh"))
