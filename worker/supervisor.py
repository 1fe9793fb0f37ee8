"""``motionscribe serve``'s embedded worker, kept alive: restarted with backoff when it dies.

The supervisor is a thread of the serve process. It starts ``python -m worker.main``, watches
it, and when it exits unasked (kill -9, a crash, out of memory) starts another after a delay
that doubles with each quick death (``BACKOFF_BASE_S`` up to ``BACKOFF_MAX_S``; a worker that
ran ``STABLE_AFTER_S`` resets it). The new worker is told the dead one's id, so it takes back
the dead one's jobs at once (their lease holder is gone) instead of waiting for the leases to
run out, and removes their temporary files.

The state goes to a small JSON file (``status_path``) that ``/healthz`` reads
(:func:`app.health.read_worker_status`), so every web process of this serve sees it: ``ok``
(running), ``restarting`` (dead, a new one is coming), ``down`` (it keeps dying, or the
supervisor itself stopped writing). The file is rewritten every ``HEARTBEAT_S``; a file older
than ``app.health.STALE_AFTER_S`` means the supervisor is gone.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

log = logging.getLogger(__name__)

BACKOFF_BASE_S = 1.0
BACKOFF_MAX_S = 30.0
STABLE_AFTER_S = 30.0  # a worker that lived this long resets the backoff
DOWN_AFTER_DEATHS = 5  # this many quick deaths in a row: report "down" (and keep trying)
HEARTBEAT_S = 1.0


class WorkerSupervisor:
    """Start, watch and restart one worker process; :meth:`stop` ends both."""

    def __init__(
        self,
        *,
        status_path: Path,
        env: dict[str, str] | None = None,
        command: list[str] | None = None,
        backoff_base_s: float = BACKOFF_BASE_S,
        backoff_max_s: float = BACKOFF_MAX_S,
        stable_after_s: float = STABLE_AFTER_S,
    ) -> None:
        self.status_path = status_path
        self.env = dict(os.environ if env is None else env)
        self.command = command or [sys.executable, "-m", "worker.main"]
        self.backoff_base_s = backoff_base_s
        self.backoff_max_s = backoff_max_s
        self.stable_after_s = stable_after_s
        self.process: subprocess.Popen[bytes] | None = None
        self.state = "restarting"
        self.restarts = 0
        self.quick_deaths = 0
        self.last_exit: int | None = None
        self._started_at = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="worker-supervisor", daemon=True)

    def start(self) -> None:
        """Start the first worker (before the web server opens) and the watching thread."""
        self.status_path.parent.mkdir(parents=True, exist_ok=True)
        self._spawn(reclaim_from=None)
        self._thread.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop watching, then SIGTERM the worker (SIGKILL after ``timeout_s``)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        process = self.process
        if process is not None and process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        self.status_path.unlink(missing_ok=True)

    # --- internals ------------------------------------------------------------------------------

    def _spawn(self, reclaim_from: str | None) -> None:
        command = list(self.command)
        if reclaim_from:
            command += ["--reclaim", reclaim_from]
        self.process = subprocess.Popen(command, env=self.env)
        self._started_at = time.monotonic()
        self.state = "ok"
        self._write()

    def _watch(self) -> None:
        next_beat = 0.0
        while not self._stop.is_set():
            process = self.process
            assert process is not None
            code = process.poll()
            if code is not None:
                self._restart_after(process.pid, code)
                continue
            now = time.monotonic()
            if now >= next_beat:
                self._write()
                next_beat = now + HEARTBEAT_S
            self._stop.wait(0.2)

    def _restart_after(self, pid: int, code: int) -> None:
        lived_s = time.monotonic() - self._started_at
        self.last_exit = code
        self.quick_deaths = 0 if lived_s >= self.stable_after_s else self.quick_deaths + 1
        delay = min(self.backoff_max_s, self.backoff_base_s * 2 ** max(0, self.quick_deaths - 1))
        self.state = "down" if self.quick_deaths >= DOWN_AFTER_DEATHS else "restarting"
        log.error(
            "the embedded worker (pid %d) exited with %s after %.1f s; restarting in %.0f s",
            pid,
            _describe_exit(code),
            lived_s,
            delay,
        )
        self._write(retry_in_s=delay)
        deadline = time.monotonic() + delay
        while not self._stop.is_set() and time.monotonic() < deadline:
            self._write(retry_in_s=deadline - time.monotonic())
            self._stop.wait(min(HEARTBEAT_S, max(0.0, deadline - time.monotonic())))
        if self._stop.is_set():
            return
        self.restarts += 1
        # The worker's id is hostname:pid (worker.main.default_worker_id).
        self._spawn(reclaim_from=f"{socket.gethostname()}:{pid}")
        log.warning("embedded worker restarted (pid %d)", self.process.pid if self.process else -1)

    def _write(self, retry_in_s: float | None = None) -> None:
        status = {
            "state": self.state,
            "pid": self.process.pid if self.process is not None else None,
            "restarts": self.restarts,
            "last_exit": self.last_exit,
            "retry_in_s": None if retry_in_s is None else round(retry_in_s, 1),
            "updated_at": time.time(),
        }
        tmp = self.status_path.with_name(f".{self.status_path.name}.{os.getpid()}")
        tmp.write_text(json.dumps(status))
        os.replace(tmp, self.status_path)


def _describe_exit(code: int) -> str:
    if code < 0:
        import signal

        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"status {code}"
