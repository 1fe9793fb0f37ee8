"""A killed worker is restarted and finishes its job, and ``/healthz`` says when the worker is
silent (kill -9 once stalled every job for good while ``/healthz`` said 200).

Here ``serve`` runs as a real process; its worker is killed with SIGKILL in the middle of a
render, twice. Each time ``/healthz`` stops answering 200 while the worker is dead, the
supervisor starts a new worker, and that worker takes the dead one's job back at once (long
before its 60 s lease would run out), removes its temporaries and finishes the render.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.demo.synthetic import make_clip
from tests.utils import free_port
from tests.utils.processes import child_pids
from worker.supervisor import DOWN_AFTER_DEATHS

ROOT = Path(__file__).resolve().parents[2]
LEASE_S = 60  # the default: a reclaim that waited for the lease would take a minute
# Kills per run; MOTIONSCRIBE_KILL_ROUNDS=10 (say) for the longer run in docs/security.md.
N_KILLS = int(os.environ.get("MOTIONSCRIBE_KILL_ROUNDS", "2"))


def _wait(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _health(base: str) -> tuple[int, dict]:
    response = httpx.get(f"{base}/healthz", timeout=5)
    return response.status_code, response.json()


@pytest.mark.slow
def test_serve_restarts_killed_worker_and_finishes_its_job(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.pop("DATABASE_URL", None)
    env.update(
        PYTHONPATH=str(ROOT),
        MOTIONSCRIBE_JOB_LEASE_S=str(LEASE_S),
        MOTIONSCRIBE_WORKER_POLL_S="0.2",
        # Long enough to see "restarting" from outside.
        MOTIONSCRIBE_WORKER_RESTART_BACKOFF_S="2",
    )
    data_dir = tmp_path / "data"
    created = subprocess.run(
        [sys.executable, "-m", "app.cli", "users", "create", "root", "--role", "admin"]
        + ["--data-dir", str(data_dir), "--token"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert created.returncode == 0, created.stderr
    headers = {"Authorization": f"Bearer {created.stdout.strip().splitlines()[-1]}"}
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    log_path = tmp_path / "serve.log"
    with log_path.open("wb") as log:
        server = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--data-dir", str(data_dir)]
            + ["--port", str(port)],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    try:

        def ready():
            try:
                return _health(base)[0] == 200
            except httpx.HTTPError:
                assert server.poll() is None, log_path.read_text()
                return False

        _wait(ready, 60, "serve to answer /healthz")
        status, body = _health(base)
        assert body["worker"] == "ok" and body["worker_restarts"] == 0, body

        media = data_dir / "media"
        for kill in range(1, N_KILLS + 1):
            # A 30 s clip renders for several seconds: time to kill the worker in the middle.
            bvh = make_clip("walk", rng=np.random.default_rng(kill), duration_s=30.0).encode()
            upload = httpx.post(
                f"{base}/api/v1/clips",
                files={"file": (f"walk-{kill}.bvh", bvh)},
                headers=headers,
                timeout=30,
            )
            assert upload.status_code == 201, upload.text
            clip_id = upload.json()["id"]

            def clip(clip_id=clip_id):
                return httpx.get(f"{base}/api/v1/clips/{clip_id}", headers=headers).json()

            _wait(lambda: clip()["render_status"] == "rendering", 60, "the render to start")
            _wait(lambda: list(media.glob("videos/.tmp-*")), 30, "the render's temporary")
            [worker_pid] = child_pids(server.pid)
            os.kill(worker_pid, signal.SIGKILL)
            killed_at = time.monotonic()

            # Dead worker: /healthz is not 200 until a new one runs.
            status, body = _wait(
                lambda: (s := _health(base))[1]["worker"] != "ok" and s, 10, "health to notice"
            )
            # After DOWN_AFTER_DEATHS quick deaths in a row the supervisor says "down" (and
            # keeps restarting, further apart).
            states = {"restarting"} if kill < DOWN_AFTER_DEATHS else {"restarting", "down"}
            assert status == 503 and body["worker"] in states, body
            assert body["status"] == "down"

            _wait(lambda: clip()["render_status"] == "ready", 120, "the new worker's render")
            if kill <= 2:  # later restarts wait longer (backoff), up to BACKOFF_MAX_S
                assert time.monotonic() - killed_at < LEASE_S / 2, "waited for the lease"
            status, body = _health(base)
            assert status == 200 and body["worker"] == "ok", body
            assert body["worker_restarts"] == kill
            [new_pid] = child_pids(server.pid)
            assert new_pid != worker_pid
            # The killed render's temporaries are gone; only finished files remain.
            assert not list(media.glob("*/.tmp-*")), list(media.glob("*/.tmp-*"))
            assert (media / f"videos/{clip_id}.mp4").is_file()
        text = log_path.read_text()
        assert text.count("exited with signal SIGKILL") == N_KILLS, text
        # Each time the new worker took the job back from the dead one (not by lease expiry).
        assert text.count(": back in the queue") == N_KILLS, text
        server.send_signal(signal.SIGTERM)
        assert server.wait(timeout=30) == 0
        assert not child_pids(server.pid)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()


def test_healthz_reports_external_worker_and_queue_age(client):
    status, body = client.get("/healthz").status_code, client.get("/healthz").json()
    assert status == 200
    assert body["worker"] == "external" and body["database"] == "ok"
    assert body["oldest_queued_s"] is None


def test_healthz_is_503_when_supervisor_is_silent(app, tmp_path):
    from fastapi.testclient import TestClient

    stale = tmp_path / "worker.json"
    stale.write_text('{"state": "ok", "restarts": 0, "updated_at": 0}')
    app.state.settings = app.state.settings.model_copy(update={"worker_status_file": str(stale)})
    from app import main as app_main

    # The client's exit runs the lifespan's shutdown, which closes this app's pools.
    with TestClient(app_main.create_app(app.state.settings, migrate=False)) as client:
        response = client.get("/healthz")
    assert response.status_code == 503
    assert response.json()["worker"] == "down"
