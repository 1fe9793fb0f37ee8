"""Looking at the processes a real `motionscribe serve` started (Linux /proc)."""

from __future__ import annotations

from pathlib import Path


def child_pids(pid: int) -> list[int]:
    """Child processes of every thread of ``pid`` (serve's supervisor thread starts the worker)."""
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            pass
    return found


def wait_until_healthy(server, base_url: str, *, timeout_s: float = 60.0) -> None:
    """Wait for a started ``motionscribe serve`` (a Popen) to answer ``/healthz`` with 200;
    AssertionError (with its output, when piped) if it exits first or takes too long."""
    import time

    import httpx

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if httpx.get(f"{base_url}/healthz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if server.poll() is not None:
            output = server.stdout.read() if server.stdout else ""
            raise AssertionError(f"serve exited with {server.returncode} before healthy: {output}")
        assert time.monotonic() < deadline, f"serve did not answer /healthz in {timeout_s:g} s"
        time.sleep(0.2)
