"""Issue 17, attacks 1 and 2: what a large body costs the server before it answers.

Starts a real ``motionscribe serve`` (SQLite, no worker) and, over raw sockets, streams large
bodies the way an attacker would, measuring the server process's resident memory every 20 ms:

- baseline: a sentence check by an annotator (the idle RSS is printed too);
- 2 GB ``multipart/form-data`` to ``POST /api/v1/sentences/check``: without credentials, with a
  made-up token, and with a real annotator's token (held to the 1 MiB JSON cap);
- 1.5 GB file part to ``POST /login`` (the sign-in form, open to everyone: 64 KiB cap);
- the same two with the size declared in Content-Length.

For each: the answer, the body bytes the client had sent when the answer came (what the
kernel's socket buffers took, not what the server read), the time to the answer, and the
server's peak RSS as a ratio to the baseline request's.

    python bench/bench_body_attack.py [--gigabytes 2]

Against an older checkout (the before figures): ``PYTHONPATH=<checkout> python bench/...``.
"""

from __future__ import annotations

import argparse
import os
import re
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
MOTIONSCRIBE = Path(sys.executable).parent / "motionscribe"
CHUNK = b"x" * (1024 * 1024)


class PeakRss:
    """The peak resident memory of a process tree, sampled every 20 ms while in use."""

    def __init__(self, pid: int) -> None:
        self.process = psutil.Process(pid)
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def now(self) -> int:
        processes = [self.process, *self.process.children(recursive=True)]
        return sum(p.memory_info().rss for p in processes if p.is_running())

    def _sample(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self.now())
            time.sleep(0.02)

    def __enter__(self) -> PeakRss:
        self.peak = self.now()
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join()


def attack(port: int, head: str, n_bytes: int, *, chunked: bool) -> tuple[str, int, float]:
    """Send ``head`` then up to ``n_bytes`` of body, stopping at the first byte of an answer;
    returns (status line, body bytes sent, seconds to the answer)."""
    started = time.perf_counter()
    sent = 0
    with socket.create_connection(("127.0.0.1", port), timeout=120) as connection:
        connection.sendall(head.encode())
        while sent < n_bytes:
            readable, writable, _ = select.select([connection], [connection], [], 60)
            if readable:
                break
            if writable:
                piece = CHUNK[: min(len(CHUNK), n_bytes - sent)]
                frame = f"{len(piece):x}\r\n".encode() + piece + b"\r\n" if chunked else piece
                try:
                    connection.sendall(frame)
                except (BrokenPipeError, ConnectionResetError):
                    break
                sent += len(piece)
        if chunked and sent >= n_bytes:
            connection.sendall(b"0\r\n\r\n")
        answer = connection.recv(4096).decode("latin-1")
    return answer.split("\r\n", 1)[0], sent, time.perf_counter() - started


def start_server(data_dir: Path) -> tuple[subprocess.Popen[str], int, str]:
    env = {**os.environ, "MOTIONSCRIBE_DATA_DIR": str(data_dir)}
    created = subprocess.run(
        [MOTIONSCRIBE, "users", "create", "ann", "--role", "annotator", "--token",
         "--data-dir", data_dir],
        capture_output=True, text=True, env=env, check=True,
    )  # fmt: skip
    token = created.stdout.strip().splitlines()[-1]
    server = subprocess.Popen(
        [MOTIONSCRIBE, "serve", "--no-worker", "--port", "0", "--data-dir", data_dir],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
    )  # fmt: skip
    assert server.stdout is not None
    for line in server.stdout:
        found = re.search(r"listening on http://[^:]+:(\d+)", line)
        if found:
            threading.Thread(target=server.stdout.read, daemon=True).start()  # drain the log
            return server, int(found.group(1)), token
    raise RuntimeError("serve did not start")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--gigabytes", type=float, default=2.0)
    args = parser.parse_args()
    n_bytes = int(args.gigabytes * 1024**3)
    with tempfile.TemporaryDirectory() as tmp:
        server, port, token = start_server(Path(tmp))
        try:
            time.sleep(3)  # the model warm-up thread and first imports settle
            rss = PeakRss(server.pid)
            idle = rss.now()
            check = "POST /api/v1/sentences/check HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            multipart = "Content-Type: multipart/form-data; boundary=x\r\n"
            chunked = "Transfer-Encoding: chunked\r\n"
            sentence = b'{"sentence": "a person walks forward and waves with the right hand"}'
            login = f"POST /login HTTP/1.1\r\nHost: 127.0.0.1\r\n{multipart}"
            part = 1.5 / 2.0 * n_bytes
            cases = [
                (
                    "a sentence check, annotator (baseline)",
                    f"{check}Authorization: Bearer {token}\r\nContent-Type: application/json\r\n"
                    f"Content-Length: {len(sentence)}\r\n\r\n{sentence.decode()}",
                    0,
                    False,
                ),
                (
                    "2 GB multipart, no credentials",
                    f"{check}{multipart}{chunked}\r\n",
                    n_bytes,
                    True,
                ),
                (
                    "2 GB multipart, made-up token",
                    f"{check}Authorization: Bearer nope\r\n{multipart}{chunked}\r\n",
                    n_bytes,
                    True,
                ),
                (
                    "2 GB multipart, annotator's token",
                    f"{check}Authorization: Bearer {token}\r\n{multipart}{chunked}\r\n",
                    n_bytes,
                    True,
                ),
                (
                    "2 GB multipart, no credentials, Content-Length",
                    f"{check}{multipart}Content-Length: {n_bytes}\r\n\r\n",
                    n_bytes,
                    False,
                ),
                ("1.5 GB file part to /login", f"{login}{chunked}\r\n", int(part), True),
                (
                    "1.5 GB file part to /login, Content-Length",
                    f"{login}Content-Length: {int(part)}\r\n\r\n",
                    int(part),
                    False,
                ),
            ]
            print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
            print(f"idle server RSS {idle / 1e6:.0f} MB")
            print("| request | answer | body bytes sent | seconds | peak RSS MB | / baseline |")
            print("|---|---|---|---|---|---|")
            baseline = 0
            for label, head, size, is_chunked in cases:
                rss = PeakRss(server.pid)
                with rss:
                    status, sent, seconds = attack(port, head, size, chunked=is_chunked)
                baseline = baseline or rss.peak
                print(
                    f"| {label} | {status.removeprefix('HTTP/1.1 ')} | {sent:,} | {seconds:.3f} "
                    f"| {rss.peak / 1e6:.0f} | {rss.peak / baseline:.2f} |"
                )
        finally:
            server.terminate()
            server.wait(timeout=30)


if __name__ == "__main__":
    main()
