"""`motionscribe serve --workers 2` as real processes: one port, one worker, shared limits."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from tests.utils import free_port
from tests.utils.processes import child_pids

METRICS_TOKEN = "metrics-token-for-the-test"
PER_MINUTE = 4
_PROCESS_SAMPLE = re.compile(r'^motionscribe_process_http_requests\{pid="([^"]+)"\} (\S+)$', re.M)


def _command_line(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _requests_by_process(base: str) -> dict[str, float]:
    response = httpx.get(
        f"{base}/metrics", headers={"Authorization": f"Bearer {METRICS_TOKEN}"}, timeout=10
    )
    assert response.status_code == 200, response.text
    return {pid: float(value) for pid, value in _PROCESS_SAMPLE.findall(response.text)}


@pytest.fixture()
def two_web_processes(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.pop("DATABASE_URL", None)
    env.pop("PROMETHEUS_MULTIPROC_DIR", None)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parent.parent)
    env["MOTIONSCRIBE_METRICS_TOKEN"] = METRICS_TOKEN
    env["MOTIONSCRIBE_LOGIN_PER_MINUTE"] = str(PER_MINUTE)
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--data-dir", str(tmp_path / "data")]
        + ["--host", "127.0.0.1", "--port", str(port), "--workers", "2"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    base = f"http://127.0.0.1:{port}"
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(server.stdout), daemon=True)
    reader.start()
    try:
        # Both web processes started (each logs its startup), not just the first to answer.
        deadline = time.monotonic() + 120
        while sum("Application startup complete" in line for line in list(lines)) < 2:
            assert server.poll() is None, "".join(lines)
            assert time.monotonic() < deadline, "two web processes did not start:\n" + "".join(
                lines
            )
            time.sleep(0.2)
        assert httpx.get(f"{base}/readyz", timeout=10).status_code == 200
        yield server, base
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


@pytest.mark.slow
def test_two_web_processes_share_one_port_one_worker_and_the_login_limit(two_web_processes):
    server, base = two_web_processes
    children = {pid: _command_line(pid) for pid in child_pids(server.pid)}
    workers = [pid for pid, line in children.items() if "worker.main" in line]
    web = [pid for pid, line in children.items() if "multiprocessing" in line and "spawn" in line]
    assert len(workers) == 1, children
    assert len(web) >= 2, children

    # Wrong passwords for one name from one address, each on a new connection and many at
    # once. Which process accepts a connection is the kernel's choice, so a round where one
    # process took every attempt proves nothing: try another name (the per-address budget,
    # 5x the per-name one, allows a few rounds).
    def attempt(name: str) -> int:
        response = httpx.post(
            f"{base}/api/v1/auth/login",
            json={"name": name, "password": "not her password"},
            timeout=30,
        )
        return response.status_code

    rounds = []
    for round_ in range(4):
        before = _requests_by_process(base)
        with ThreadPoolExecutor(max_workers=16) as pool:
            statuses = list(pool.map(attempt, [f"alice-{round_}"] * (6 * PER_MINUTE)))
        after = _requests_by_process(base)
        answered = {pid: after[pid] - before.get(pid, 0.0) for pid in after}
        rounds.append((answered, statuses))
        if sum(n >= 2 for n in answered.values()) >= 2:  # the scrape itself counts one
            break
    else:
        pytest.fail(f"one process answered every attempt in every round: {rounds}")
    # Counted once across both processes: a limit per process would let each say 401 4 times.
    assert statuses.count(401) == PER_MINUTE, rounds
    assert statuses.count(429) == len(statuses) - PER_MINUTE, rounds

    server.terminate()
    assert server.wait(timeout=30) == 0
    time.sleep(0.5)
    left = [pid for pid in children if Path(f"/proc/{pid}").exists() and _command_line(pid)]
    assert not left, f"serve left processes running: {[children[p] for p in left]}"
