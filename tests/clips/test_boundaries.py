"""GET /api/v1/clips/{id}/boundaries: suggestions from the uploaded BVH, researchers only."""

from __future__ import annotations

import numpy as np

from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.motion.bvh import write_bvh
from tests.utils import make_user
from tests.utils.motion import walk_then_squat


def _upload(client, headers, data: bytes, filename: str = "clip.bvh") -> dict:
    response = client.post("/api/v1/clips", files={"file": (filename, data)}, headers=headers)
    assert response.status_code == 201, response.text
    return response.json()


def test_read_clip_boundaries_near_junction(client, session_factory):
    _, headers = make_user(session_factory, "researcher")
    motion, junction = walk_then_squat(2)
    clip = _upload(client, headers, write_bvh(motion, precision=6).encode(), "walk-squat.bvh")
    response = client.get(f"/api/v1/clips/{clip['id']}/boundaries", headers=headers)
    assert response.status_code == 200, response.text
    body = response.json()
    print(body["boundaries_s"], junction)
    assert body["clip_id"] == clip["id"] and body["fps"] == clip["fps"]
    assert body["method"] == "velocity-minima+two-window-divergence"
    times = np.array(body["boundaries_s"])
    assert np.min(np.abs(times - junction)) <= 0.35
    # Exact frames of the clip's own rate, and times shown as frame / fps.
    assert body["frames"] == sorted(set(body["frames"]))
    assert all(0 < f < clip["n_frames"] for f in body["frames"])
    assert body["boundaries_s"] == [f / clip["fps"] for f in body["frames"]]
    assert body["curve_fps"] == 15.0
    assert len(body["speed"]) == int(np.floor((clip["n_frames"] - 1) / clip["fps"] * 15 + 1e-6)) + 1


def test_read_clip_boundaries_needs_researcher(client, session_factory):
    _, researcher = make_user(session_factory, "researcher")
    _, annotator = make_user(session_factory, "annotator")
    bvh = make_clip("wave", rng=np.random.default_rng(0)).encode()
    clip = _upload(client, researcher, bvh)
    url = f"/api/v1/clips/{clip['id']}/boundaries"
    assert client.get(url, headers=annotator).status_code == 403
    assert client.get(url).status_code == 401


def test_read_clip_boundaries_unknown_or_missing_file_404(client, session_factory, settings):
    _, headers = make_user(session_factory, "researcher")
    response = client.get("/api/v1/clips/999/boundaries", headers=headers)
    assert response.status_code == 404
    assert response.json() == {"detail": "clip 999 not found"}
    clip = _upload(client, headers, make_clip("bow", rng=np.random.default_rng(1)).encode())
    with session_factory() as session:
        (settings.media_dir / session.get(Clip, clip["id"]).bvh_path).unlink()
    response = client.get(f"/api/v1/clips/{clip['id']}/boundaries", headers=headers)
    assert response.status_code == 404
    assert "BVH file is missing" in response.json()["detail"]
