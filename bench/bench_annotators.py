"""Annotators under load: N concurrent annotators submitting sentences to one ``serve`` on SQLite.

Starts ``motionscribe serve --data-dir <tmp> --host 127.0.0.1 --port <free> --no-worker`` (the
embedded default: SQLite in WAL mode), makes an admin with the CLI (``users create --token``),
researcher and annotator accounts and tokens through the users API, uploads a few synthetic
clips, then:

1. baseline: one annotator submitting sequentially for ``--baseline-seconds``;
2. load: ``--annotators`` threads, each with its own keep-alive ``httpx.Client`` and token,
   submitting valid, varied sentences to ``POST /api/v1/clips/{id}/annotations`` for
   ``--seconds`` (each loop also stops at ``--max-requests-per-annotator``).

Afterwards it reads the database file directly and checks that every accepted annotation (201
with an id) is there: the ids must match exactly (none lost, none stored unacknowledged).
Prints requests/s, p50/p99 latency and errors by status per phase, and the throughput ratio
to the sequential baseline. Traffic goes to 127.0.0.1 only; the server is stopped at the end.
The rate limit is lifted for the run (MOTIONSCRIBE_ANNOTATIONS_PER_MINUTE). Client threads and
the server share the machine's cores, so the numbers are a floor for a separate client.

    python bench/bench_annotators.py [--seconds 60] [--annotators 50] [--clips 4]
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from app.demo.synthetic import make_clip

HOST = "127.0.0.1"
SUBJECTS = ("a person", "he", "she", "someone")
OPENINGS = (
    "{s} walks forward",
    "{s} slowly walks ahead",
    "{s} raises the right hand",
    "{s} waves with the left hand",
    "{s} bows and stands up",
    "{s} squats down low",
    "{s} jumps over something",
    "{s} kicks with the right leg",
    "{s} punches forward twice",
    "{s} turns around to the left",
    "{s} steps back carefully",
    "{s} runs in a circle",
)
ENDINGS = (
    "",
    " and then stops",
    " while looking down",
    " with both arms moving",
    " and turns to the right",
    " at a normal pace",
    " very quickly",
    " and returns to the start",
)


def sentence_for(rng: np.random.Generator) -> tuple[str, str]:
    subject = SUBJECTS[int(rng.integers(len(SUBJECTS)))]
    opening = OPENINGS[int(rng.integers(len(OPENINGS)))].format(s=subject)
    text = opening + ENDINGS[int(rng.integers(len(ENDINGS)))]
    return subject, text[0].upper() + text[1:] + "."


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def motionscribe_command() -> list[str]:
    script = Path(sys.executable).with_name("motionscribe")
    return [str(script)] if script.exists() else [sys.executable, "-m", "app.cli"]


def server_env(data_dir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.pop("DATABASE_URL", None)  # the embedded default: SQLite inside the data dir
    env["MOTIONSCRIBE_DATA_DIR"] = str(data_dir)
    env["MOTIONSCRIBE_ANNOTATIONS_PER_MINUTE"] = "100000000"
    return env


def wait_healthy(base: str, process: subprocess.Popen[bytes], timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise SystemExit(f"serve exited with status {process.returncode} before /healthz")
        try:
            if httpx.get(f"{base}/healthz", timeout=2.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise SystemExit(f"serve did not answer /healthz within {timeout_s:.0f} s")


def check(response: httpx.Response, expected: int = 200) -> dict:  # type: ignore[type-arg]
    if response.status_code != expected:
        raise SystemExit(
            f"{response.request.method} {response.request.url}: "
            f"{response.status_code} {response.text[:300]}"
        )
    return response.json()  # type: ignore[no-any-return]


@dataclass
class Results:
    latencies_s: list[float] = field(default_factory=list)
    statuses: Counter[str] = field(default_factory=Counter)
    accepted_ids: list[int] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    wall_s: float = 0.0

    def add(self, status: str, latency_s: float, annotation_id: int | None) -> None:
        with self.lock:
            self.statuses[status] += 1
            self.latencies_s.append(latency_s)
            if annotation_id is not None:
                self.accepted_ids.append(annotation_id)

    @property
    def n_requests(self) -> int:
        return sum(self.statuses.values())


def annotate_loop(
    base: str,
    token: str,
    clips: list[tuple[int, float]],
    deadline: float,
    max_requests: int,
    seed: int,
    results: Results,
) -> None:
    """One annotator: submit until the deadline (or ``max_requests``), record every outcome."""
    rng = np.random.default_rng(seed)
    headers = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=base, headers=headers, timeout=30.0) as client:
        for _ in range(max_requests):
            if time.monotonic() >= deadline:
                return
            clip_id, duration = clips[int(rng.integers(len(clips)))]
            subject, text = sentence_for(rng)
            body = {"time_s": round(float(rng.uniform(0, duration)), 3), "subject": subject}
            body["sentence"] = text
            started = time.perf_counter()
            try:
                response = client.post(f"/api/v1/clips/{clip_id}/annotations", json=body)
            except httpx.TimeoutException:
                results.add("timeout", time.perf_counter() - started, None)
                continue
            except httpx.TransportError as e:
                results.add(type(e).__name__, time.perf_counter() - started, None)
                continue
            latency = time.perf_counter() - started
            annotation_id = None
            if response.status_code == 201:
                annotation_id = response.json().get("id")
            results.add(str(response.status_code), latency, annotation_id)


def run_phase(
    base: str,
    tokens: list[str],
    clips: list[tuple[int, float]],
    seconds: float,
    max_requests: int,
    seed: int,
) -> Results:
    results = Results()
    deadline = time.monotonic() + seconds
    threads = [
        threading.Thread(
            target=annotate_loop,
            args=(base, token, clips, deadline, max_requests, seed + i, results),
            daemon=True,
        )
        for i, token in enumerate(tokens)
    ]
    started = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=seconds + 60)
    results.wall_s = time.perf_counter() - started
    return results


def stored_annotation_ids(data_dir: Path) -> list[int]:
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{data_dir / 'motionscribe.db'}")
    with engine.connect() as connection:
        ids = [row[0] for row in connection.execute(text("SELECT id FROM annotations"))]
    engine.dispose()
    return ids


def setup(
    base: str, data_dir: Path, n_annotators: int, n_clips: int
) -> tuple[list[tuple[int, float]], list[str]]:
    completed = subprocess.run(
        [*motionscribe_command(), "users", "create", "bench-admin", "--role", "admin"]
        + ["--data-dir", str(data_dir), "--token"],
        env=server_env(data_dir),
        capture_output=True,
        text=True,
        check=True,
    )
    admin_token = completed.stdout.strip().splitlines()[-1]
    admin = httpx.Client(
        base_url=base, headers={"Authorization": f"Bearer {admin_token}"}, timeout=30.0
    )

    def new_user(name: str, role: str) -> str:
        user = check(admin.post("/api/v1/users", json={"name": name, "role": role}), 201)
        token = check(admin.post(f"/api/v1/users/{user['id']}/tokens", json={}), 201)
        return str(token["token"])

    researcher = new_user("bench-researcher", "researcher")
    tokens = [new_user(f"bench-annotator-{i:03d}", "annotator") for i in range(n_annotators + 1)]
    rng = np.random.default_rng(0)
    clips = []
    actions = ("walk", "wave", "bow", "squat", "run", "kick", "jump", "punch")
    with httpx.Client(
        base_url=base, headers={"Authorization": f"Bearer {researcher}"}, timeout=60.0
    ) as client:
        for i in range(n_clips):
            action = actions[i % len(actions)]
            data = make_clip(action, rng=rng).encode()
            files = {"file": (f"bench_{action}_{i}.bvh", data, "application/octet-stream")}
            clip = check(client.post("/api/v1/clips", files=files), 201)
            clips.append((int(clip["id"]), float(clip["duration_s"])))
    # Every sentence shape the annotators use must pass the quality checks.
    with httpx.Client(
        base_url=base, headers={"Authorization": f"Bearer {tokens[0]}"}, timeout=30.0
    ) as client:
        for opening in OPENINGS:
            for ending in ENDINGS:
                text = (opening + ending).format(s="someone").capitalize() + "."
                verdict = check(client.post("/api/v1/sentences/check", json={"sentence": text}))
                if not verdict["ok"]:
                    raise SystemExit(f"bench sentence {text!r} fails the checks: {verdict}")
    admin.close()
    return clips, tokens


def row(label: str, n_annotators: int, results: Results, baseline_rps: float | None) -> str:
    rps = results.n_requests / results.wall_s if results.wall_s else 0.0
    accepted_rps = len(results.accepted_ids) / results.wall_s if results.wall_s else 0.0
    p50, p99 = (
        (np.percentile(results.latencies_s, [50, 99]) * 1e3) if results.latencies_s else (0, 0)
    )
    errors = ", ".join(f"{s}: {n}" for s, n in sorted(results.statuses.items()) if s != "201")
    ratio = f"{accepted_rps / baseline_rps:.2f}x" if baseline_rps else "1.00x"
    return (
        f"| {label} | {n_annotators} | {results.wall_s:.1f} | {results.n_requests} | "
        f"{len(results.accepted_ids)} | {rps:.1f} | {p50:.1f} | {p99:.1f} | {errors or 'none'} | "
        f"{ratio} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the load phase")
    parser.add_argument("--baseline-seconds", type=float, default=10.0)
    parser.add_argument("--annotators", type=int, default=50)
    parser.add_argument("--clips", type=int, default=4)
    parser.add_argument("--max-requests-per-annotator", type=int, default=100_000)
    parser.add_argument("--data-dir", type=Path, help="keep the data here (default: a temp dir)")
    args = parser.parse_args()
    if args.seconds <= 0 or args.annotators < 1:
        parser.error("--seconds must be > 0 and --annotators >= 1")
    data_dir = args.data_dir or Path(tempfile.mkdtemp(prefix="bench-annotators-"))
    data_dir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    base = f"http://{HOST}:{port}"
    process = subprocess.Popen(
        [*motionscribe_command(), "serve", "--data-dir", str(data_dir), "--host", HOST]
        + ["--port", str(port), "--no-worker"],
        env=server_env(data_dir),
    )
    try:
        wait_healthy(base, process)
        clips, tokens = setup(base, data_dir, args.annotators, args.clips)
        print(
            f"load average {os.getloadavg()[0]:.2f}; {len(clips)} clips; server pid {process.pid}"
        )
        baseline = run_phase(
            base, tokens[:1], clips, args.baseline_seconds, args.max_requests_per_annotator, 1000
        )
        load = run_phase(
            base, tokens[1:], clips, args.seconds, args.max_requests_per_annotator, 2000
        )
        print(f"load average after {os.getloadavg()[0]:.2f}")
    finally:
        process.terminate()
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()

    stored = stored_annotation_ids(data_dir)
    accepted = baseline.accepted_ids + load.accepted_ids
    lost = sorted(set(accepted) - set(stored))
    unacknowledged = sorted(set(stored) - set(accepted))
    duplicates = len(accepted) - len(set(accepted))
    baseline_rps = len(baseline.accepted_ids) / baseline.wall_s
    print()
    print(
        "| phase | annotators | wall s | requests | accepted (201) | requests/s | p50 ms | "
        "p99 ms | errors by status | accepted/s vs sequential |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    print(row("sequential baseline", 1, baseline, None))
    print(row("concurrent", args.annotators, load, baseline_rps))
    print()
    print(
        f"database check: {len(stored)} annotation rows, {len(accepted)} accepted ids; "
        f"lost {len(lost)}, stored but not acknowledged {len(unacknowledged)}, "
        f"duplicate ids {duplicates}"
    )
    if not args.data_dir:
        shutil.rmtree(data_dir, ignore_errors=True)
    return 1 if lost or unacknowledged or duplicates else 0


if __name__ == "__main__":
    raise SystemExit(main())
