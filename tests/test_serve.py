"""The acceptance contract: `motionscribe serve` as a real process on the embedded default."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.utils import free_port
from tests.utils.processes import child_pids, wait_until_healthy


def _motionscribe(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except FileNotFoundError:
        return False
    return state != "Z"


@pytest.fixture()
def clean_env(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.pop("DATABASE_URL", None)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parent.parent)
    return env


@pytest.mark.slow
def test_serve_embedded_default_answers_healthz_and_tokens(tmp_path, clean_env):
    data_dir = tmp_path / "data"
    port = free_port()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.cli",
            "serve",
            "--data-dir",
            str(data_dir),
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        env=clean_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        wait_until_healthy(server, f"http://127.0.0.1:{port}")
        assert (data_dir / "motionscribe.db").is_file(), "SQLite database not inside --data-dir"

        created = _motionscribe(
            "users",
            "create",
            "root",
            "--role",
            "admin",
            "--data-dir",
            str(data_dir),
            "--token",
            env=clean_env,
        )
        assert created.returncode == 0, created.stderr
        token = created.stdout.strip().splitlines()[-1]
        headers = {"Authorization": f"Bearer {token}"}
        response = httpx.get(f"http://127.0.0.1:{port}/api/v1/clips", headers=headers, timeout=10)
        assert response.status_code == 200, response.text
        assert httpx.get(f"http://127.0.0.1:{port}/api/v1/clips", timeout=10).status_code == 401

        duplicate = _motionscribe(
            "users", "create", "root", "--role", "admin", "--data-dir", str(data_dir), env=clean_env
        )
        assert duplicate.returncode == 1 and "already exists" in duplicate.stderr

        # SIGTERM stops the service and the worker it started (no orphan left claiming jobs).
        children = child_pids(server.pid)
        assert children, "serve started no worker process"
        server.terminate()
        assert server.wait(timeout=30) == 0
        # INFO by default: the start line with the URL, one access line per request.
        output = server.stdout.read()
        assert f" INFO app.cli.processes: listening on http://127.0.0.1:{port} (" in output, output
        # The HTTP stack it runs on (app/http_stack.py): uvicorn's C parser and loop by default.
        assert f"listening on http://127.0.0.1:{port} (httptools + uvloop, data " in output, output
        assert re.search(r"GET /api/v1/clips 200 [\d.]+ ms user=1 \[req=\w+\]", output), output
        assert re.search(r"GET /api/v1/clips 401 [\d.]+ ms user=- \[req=\w+\]", output), output
        assert "worker" in output and " started: lease " in output, output
        deadline = time.monotonic() + 15
        while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(pid) for pid in children), "worker outlived serve"
    finally:
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()


@pytest.mark.slow
def test_serve_json_logs_request_ids_into_jobs_and_metrics_across_processes(tmp_path, clean_env):
    """serve --port 0 --log-format json with its worker: the request id of an upload reaches the
    worker's job line, and /metrics sums the web process's and the worker's samples."""
    data_dir = tmp_path / "data"
    env = {**clean_env, "MOTIONSCRIBE_METRICS_TOKEN": "scrape-me"}
    created = _motionscribe(
        "users", "create", "r", "--role", "researcher", "--data-dir", str(data_dir), "--token",
        env=env,
    )  # fmt: skip
    assert created.returncode == 0, created.stderr
    headers = {"Authorization": f"Bearer {created.stdout.strip().splitlines()[-1]}"}
    server = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--data-dir", str(data_dir), "--port", "0",
         "--log-format", "json"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(server.stdout), daemon=True)
    reader.start()

    def entries():
        return [json.loads(line) for line in list(lines) if line.startswith("{")]

    try:
        deadline = time.monotonic() + 60
        while not any(e["message"].startswith("listening on ") for e in entries()):
            assert server.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.1)
        (start,) = [e for e in entries() if e["message"].startswith("listening on ")]
        base = start["message"].split()[2]
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+", base) and not base.endswith(":0")
        while httpx.get(f"{base}/readyz", timeout=5).status_code != 200:
            assert time.monotonic() < deadline, "".join(lines)
            time.sleep(0.2)

        import numpy as np

        from app.demo.synthetic import make_clip

        bvh = make_clip("wave", rng=np.random.default_rng(3)).encode()
        upload = httpx.post(
            f"{base}/api/v1/clips",
            files={"file": ("wave.bvh", bvh)},
            headers={**headers, "X-Request-ID": "e2e-upload"},
            timeout=30,
        )
        assert upload.status_code == 201, upload.text
        assert upload.headers["x-request-id"] == "e2e-upload"
        clip_url = f"{base}/api/v1/clips/{upload.json()['id']}"
        while httpx.get(clip_url, headers=headers, timeout=5).json()["render_status"] != "ready":
            assert time.monotonic() < deadline + 60, "".join(lines)
            time.sleep(0.3)

        scrape = httpx.get(f"{base}/metrics", headers={"Authorization": "Bearer scrape-me"})
        assert scrape.status_code == 200
        text = scrape.text
        # Counted in the worker process, read by the web process.
        assert 'motionscribe_jobs_total{kind="render",outcome="succeeded"} 1.0' in text, text
        assert re.search(
            r'motionscribe_http_requests_total\{method="POST",route="/api/v1/clips",'
            r'status="201"\} 1\.0',
            text,
        ), text
        assert "motionscribe_job_queue_oldest_age_seconds 0.0" in text

        # A second web process on the same data directory: either one reports both.
        second = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--data-dir", str(data_dir), "--port",
             "0", "--no-worker"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        try:
            second_base = None
            while second_base is None:
                found = re.search(r"listening on (http://\S+)", second.stdout.readline())
                second_base = found.group(1) if found else None
                assert second.poll() is None and time.monotonic() < deadline + 90
            while True:
                try:
                    if httpx.get(f"{second_base}/readyz", timeout=5).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                time.sleep(0.2)
            for _ in range(3):
                assert httpx.get(f"{second_base}/api/v1/clips", headers=headers).status_code == 200
        finally:
            second.terminate()
            second.wait(timeout=30)
        text = httpx.get(f"{base}/metrics", headers={"Authorization": "Bearer scrape-me"}).text
        assert re.search(
            r'motionscribe_http_requests_total\{method="GET",route="/api/v1/clips",'
            r'status="200"\} 3\.0',
            text,
        ), text
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
        reader.join(timeout=5)
    logged = entries()
    (access,) = [
        e for e in logged if e.get("path") == "/api/v1/clips" and e.get("method") == "POST"
    ]
    assert access["request_id"] == "e2e-upload" and access["status"] == 201
    assert access["user_id"] == 1 and access["logger"] == "motionscribe.access"
    jobs = [e for e in logged if e["message"].startswith("job 1 render")]
    assert jobs and all(e["request_id"] == "e2e-upload" for e in jobs), logged
    assert any(e["message"].startswith("clip 1 rendered") for e in logged)
    assert all(set(e) >= {"time", "level", "logger", "message"} for e in logged)


def test_serve_socket_turns_nagle_off_for_each_connection():
    """serve's own socket must let asyncio set TCP_NODELAY on every accepted connection;
    with Nagle on, a keep-alive client waited ~40 ms for each response after its first."""
    import asyncio
    import socket

    from app.cli.processes import _listen

    async def nodelay_of_accepted(sock: socket.socket) -> int:
        accepted: asyncio.Future[int] = asyncio.get_running_loop().create_future()

        class Probe(asyncio.Protocol):
            def connection_made(self, transport: asyncio.BaseTransport) -> None:
                conn = transport.get_extra_info("socket")
                accepted.set_result(conn.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
                transport.close()

        server = await asyncio.get_running_loop().create_server(Probe, sock=sock)
        _, writer = await asyncio.open_connection(*sock.getsockname())
        try:
            return await asyncio.wait_for(accepted, 10)
        finally:
            writer.close()
            server.close()

    sock, _ = _listen("127.0.0.1", 0)
    # In a thread of its own: the page tests' Playwright keeps an event loop running in the
    # main thread for the whole session, and asyncio.run() refuses to start inside it.
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        assert pool.submit(asyncio.run, nodelay_of_accepted(sock)).result(timeout=30) != 0
