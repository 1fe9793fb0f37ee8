"""The acceptance contract: `motionscribe serve` as a real process on the embedded default."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.utils import free_port


def _motionscribe(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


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
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert server.poll() is None, server.stdout.read()
            assert time.monotonic() < deadline, "service did not become ready"
            time.sleep(0.2)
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
        assert duplicate.returncode == 2 and "already exists" in duplicate.stderr

        # SIGTERM stops the service and the worker it started (no orphan left claiming jobs).
        children = _children(server.pid)
        assert children, "serve started no worker process"
        server.terminate()
        assert server.wait(timeout=30) == 0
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
