"""Annotators under load: ``motionscribe serve`` against the stack's floor, in the same run.

Servers, each in its own process and database, all started before the first phase:

- the floor (``bench/floor_server.py``): FastAPI + a pydantic body + the bearer token looked up
  by SHA-256 + one INSERT and COMMIT (``sqlite3`` in WAL mode, or ``psycopg``), nothing else;
- ``motionscribe serve --no-worker`` (``--workers N`` for each N of ``--workers``) on SQLite
  (the embedded default, WAL) or, with ``--database postgresql``, on a throw-away PostgreSQL
  database; an admin made with the CLI, annotator tokens through the users API, a few uploaded
  synthetic clips. The annotation rate limit is lifted (it is still counted on every request).

Then ``--rounds`` rounds, each running every server in turn (alternating, so a change in the
machine's load hits them alike): ``--annotators`` threads, each with its own keep-alive
``httpx.Client`` and token, submit valid, varied sentences to
``POST /api/v1/clips/{id}/annotations`` for ``--seconds``. The same client code drives every
server. Afterwards every database is read: each accepted id (201) must be stored, and nothing
stored that was not acknowledged.

Every server runs on the same HTTP stack (``--http``, ``--loop``, as ``serve`` takes them; by
default httptools + uvloop when installed), and the tables name the one each server reported
at its start.

Prints one row per phase (with the load average before and after), then per server
requests/s, p50 and p99 over all its phases and the ratio of its throughput to the floor's
(per round and overall). Client threads and servers share the machine's cores.

    python bench/bench_annotators.py [--seconds 20] [--rounds 2] [--annotators 50]
    python bench/bench_annotators.py --database postgresql --workers 1 2
    python bench/bench_annotators.py --http h11 --loop asyncio   # uvicorn's pure-Python stack
"""

from __future__ import annotations

import argparse
import math
import os
import re
import secrets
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
from app.http_stack import AUTO, EVENT_LOOPS, HTTP_PARSERS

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
    cpu_s: float = 0.0  # the server's CPU time during the phase
    examples: dict[str, str] = field(default_factory=dict)  # a body per error status

    def add(self, status: str, latency_s: float, annotation_id: int | None, body: str = "") -> None:
        with self.lock:
            if status != "201" and status not in self.examples:
                self.examples[status] = body[:300]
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
            # Rounded down: rounding to the nearest ms could land past the clip's end (a 422).
            time_s = math.floor(float(rng.uniform(0, duration)) * 1000) / 1000
            body = {"time_s": time_s, "subject": subject}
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
            body_text = "" if response.status_code == 201 else f"{body} -> {response.text}"
            results.add(str(response.status_code), latency, annotation_id, body_text)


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


def setup(
    base: str, env: dict[str, str], n_annotators: int, n_clips: int
) -> tuple[list[tuple[int, float]], list[str]]:
    completed = subprocess.run(
        [*motionscribe_command(), "users", "create", "bench-admin", "--role", "admin", "--token"],
        env=env,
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
    tokens = [new_user(f"bench-annotator-{i:03d}", "annotator") for i in range(n_annotators)]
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


@dataclass
class Server:
    label: str
    base: str
    process: subprocess.Popen[bytes]
    database_url: str  # where its annotations are, for the check
    clips: list[tuple[int, float]]
    tokens: list[str]
    stack: str  # the HTTP parser and event loop, as the server's start line names them
    phases: list[Results] = field(default_factory=list)
    warmup_ids: list[int] = field(default_factory=list)
    table: str = "annotations"


START_LINE = re.compile(r"listening on http://\S+ \((\w+ \+ \w+)")


def stack_of(log_path: Path) -> str:
    """The stack a server's start line names ("httptools + uvloop"), once it answers."""
    found = START_LINE.search(log_path.read_text(errors="replace"))
    if found is None:
        raise SystemExit(f"{log_path}: no start line naming the HTTP stack")
    return found.group(1)


def stack_options(args: argparse.Namespace) -> list[str]:
    return ["--http", args.http, "--loop", args.loop]


def stop(process: subprocess.Popen[bytes]) -> None:
    process.terminate()
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


class Databases:
    """Throw-away PostgreSQL databases (dropped at the end), or SQLite files in the data dir."""

    def __init__(self, kind: str, admin_url: str, data_dir: Path) -> None:
        self.kind = kind
        self.admin_url = admin_url
        self.data_dir = data_dir
        self.created: list[str] = []

    def new(self, name: str) -> str:
        if self.kind == "sqlite":
            # serve's embedded default: motionscribe.db in its data dir
            return f"sqlite:///{self.data_dir / name / 'motionscribe.db'}"
        from sqlalchemy import create_engine, make_url, text

        database = f"bench_annotators_{os.getpid()}_{name}".replace("-", "_")
        engine = create_engine(self.admin_url, isolation_level="AUTOCOMMIT")
        with engine.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{database}"'))
        engine.dispose()
        self.created.append(database)
        return make_url(self.admin_url).set(database=database).render_as_string(hide_password=False)

    def drop_all(self) -> None:
        from sqlalchemy import create_engine, text

        if not self.created:
            return
        engine = create_engine(self.admin_url, isolation_level="AUTOCOMMIT")
        with engine.connect() as connection:
            for database in self.created:
                connection.execute(text(f'DROP DATABASE IF EXISTS "{database}" WITH (FORCE)'))
        engine.dispose()


def stored_ids(database_url: str, table: str) -> list[int]:
    from sqlalchemy import create_engine, text

    engine = create_engine(database_url)
    with engine.connect() as connection:
        ids = [row[0] for row in connection.execute(text(f"SELECT id FROM {table}"))]
    engine.dispose()
    return ids


def start_serve(
    label: str, workers: int, database_url: str, data_dir: Path, args: argparse.Namespace
) -> Server:
    data_dir.mkdir(parents=True, exist_ok=True)
    env = server_env(data_dir)
    if database_url.startswith("postgresql"):
        env["DATABASE_URL"] = database_url
    port = free_port()
    base = f"http://{HOST}:{port}"
    with (data_dir / "serve.log").open("wb") as log_file:
        process = subprocess.Popen(
            [*motionscribe_command(), "serve", "--host", HOST, "--port", str(port), "--no-worker"]
            + (["--workers", str(workers)] if workers > 1 else [])
            + stack_options(args),
            env=env,
            stdout=log_file,
            stderr=subprocess.STDOUT,
        )
    try:
        wait_healthy(base, process)
        clips, tokens = setup(base, env, args.annotators, args.clips)
    except BaseException:
        stop(process)
        raise
    return Server(
        label, base, process, database_url, clips, tokens, stack_of(data_dir / "serve.log")
    )


def start_floor(database_url: str, data_dir: Path, args: argparse.Namespace) -> Server:
    n_annotators = args.annotators
    data_dir.mkdir(parents=True, exist_ok=True)
    tokens = [secrets.token_urlsafe(32) for _ in range(n_annotators)]
    tokens_file = data_dir / "tokens.txt"
    tokens_file.write_text("\n".join(tokens) + "\n")
    port = free_port()
    base = f"http://{HOST}:{port}"
    with (data_dir / "floor.log").open("wb") as log_file:
        process = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("floor_server.py"))]
            + ["--database", database_url, "--tokens", str(tokens_file), "--port", str(port)]
            + stack_options(args),
            stdout=log_file,
            stderr=subprocess.STDOUT,
        )
    try:
        wait_healthy(base, process)
    except BaseException:
        stop(process)
        raise
    clips = [(i, 10.0) for i in range(1, 5)]
    stack = stack_of(data_dir / "floor.log")
    return Server(
        "floor (bench/floor_server.py)", base, process, database_url, clips, tokens, stack
    )


def _descendants(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            children = [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            continue
        for child in children:
            found += [child, *_descendants(child)]
    return found


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system) of ``pid`` and its live descendants (the web processes)."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for each in [pid, *_descendants(pid)]:
        try:
            fields = Path(f"/proc/{each}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / ticks
    return total


def percentiles(latencies_s: list[float]) -> tuple[float, float]:
    if not latencies_s:
        return 0.0, 0.0
    p50, p99 = np.percentile(latencies_s, [50, 99]) * 1e3
    return float(p50), float(p99)


def errors_of(statuses: Counter[str]) -> str:
    return ", ".join(f"{s}: {n}" for s, n in sorted(statuses.items()) if s != "201") or "none"


def rps(results: Results) -> float:
    return results.n_requests / results.wall_s if results.wall_s else 0.0


def cpu_ms(results: Results) -> float:
    return 1e3 * results.cpu_s / results.n_requests if results.n_requests else 0.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each phase")
    parser.add_argument("--rounds", type=int, default=2, help="times every server is measured")
    parser.add_argument("--annotators", type=int, default=50, help="concurrent annotators")
    parser.add_argument("--clips", type=int, default=4, help="clips uploaded to each serve")
    parser.add_argument(
        "--database", choices=("sqlite", "postgresql"), default="sqlite", help="for every server"
    )
    parser.add_argument(
        "--postgres-url",
        default=os.environ.get(
            "MOTIONSCRIBE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
        ),
        help="a PostgreSQL database to create the throw-away ones from",
    )
    parser.add_argument(
        "--workers", type=int, nargs="+", default=[1], help="serve --workers N, one server each"
    )
    parser.add_argument(
        "--warmup-seconds", type=float, default=2.0, help="unmeasured load on each server first"
    )
    parser.add_argument(
        "--http", choices=sorted(HTTP_PARSERS), default=AUTO, help="uvicorn's parser, every server"
    )
    parser.add_argument(
        "--loop", choices=sorted(EVENT_LOOPS), default=AUTO, help="uvicorn's loop, every server"
    )
    parser.add_argument("--no-floor", action="store_true", help="leave the floor server out")
    parser.add_argument("--max-requests-per-annotator", type=int, default=100_000)
    parser.add_argument("--data-dir", type=Path, help="keep the data here (default: a temp dir)")
    args = parser.parse_args()
    if args.seconds <= 0 or args.annotators < 1 or args.rounds < 1 or min(args.workers) < 1:
        parser.error("--seconds must be > 0, --annotators, --rounds and --workers >= 1")
    data_dir = args.data_dir or Path(tempfile.mkdtemp(prefix="bench-annotators-"))
    data_dir.mkdir(parents=True, exist_ok=True)
    databases = Databases(args.database, args.postgres_url, data_dir)
    servers: list[Server] = []
    print(f"uptime before setup: {uptime()}")
    try:
        if not args.no_floor:
            url = databases.new("floor")
            servers.append(start_floor(url, data_dir / "floor", args))
        for workers in args.workers:
            name = f"serve-{workers}"
            label = "motionscribe serve --no-worker" + (
                f" --workers {workers}" if workers > 1 else ""
            )
            servers.append(start_serve(label, workers, databases.new(name), data_dir / name, args))
        for server in servers:
            # Not measured: first connections, statement compilation, lazy imports.
            warm_up = run_phase(
                server.base, server.tokens, server.clips, args.warmup_seconds, 100, 7
            )
            server.warmup_ids = warm_up.accepted_ids
        print()
        print(
            "| round | server | HTTP stack | requests | requests/s | p50 ms | p99 ms "
            "| server CPU ms/request | errors | load avg |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        for round_ in range(1, args.rounds + 1):
            for number, server in enumerate(servers):
                before = os.getloadavg()[0]
                cpu_before = cpu_seconds(server.process.pid)
                results = run_phase(
                    server.base,
                    server.tokens,
                    server.clips,
                    args.seconds,
                    args.max_requests_per_annotator,
                    seed=1000 * round_ + 100 * number,
                )
                results.cpu_s = cpu_seconds(server.process.pid) - cpu_before
                server.phases.append(results)
                p50, p99 = percentiles(results.latencies_s)
                print(
                    f"| {round_} | {server.label} | {server.stack} | {results.n_requests} | "
                    f"{rps(results):.1f} | "
                    f"{p50:.1f} | {p99:.1f} | {cpu_ms(results):.2f} | "
                    f"{errors_of(results.statuses)} | "
                    f"{before:.2f} -> {os.getloadavg()[0]:.2f} |",
                    flush=True,
                )
    finally:
        for server in servers:
            stop(server.process)
    print(f"\nuptime after the last phase: {uptime()}")

    floor = None if args.no_floor else servers[0]
    print()
    print(
        f"{args.annotators} annotators, {args.rounds} x {args.seconds:g} s per server, "
        f"{args.database}:"
    )
    print()
    print(
        "| server | HTTP stack | requests | accepted (201) | requests/s | p50 ms | p99 ms "
        "| CPU ms/request | errors | vs floor (per round) | vs floor |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    failed = False
    for server in servers:
        everything = Results()
        for results in server.phases:
            everything.latencies_s += results.latencies_s
            everything.statuses.update(results.statuses)
            everything.accepted_ids += results.accepted_ids
            everything.wall_s += results.wall_s
            everything.cpu_s += results.cpu_s
        p50, p99 = percentiles(everything.latencies_s)
        if floor is None or server is floor:
            per_round, overall = "", ""
        else:
            ratios = [rps(a) / rps(b) for a, b in zip(server.phases, floor.phases, strict=True)]
            per_round = ", ".join(f"{r:.2f}x" for r in ratios)
            overall = f"{rps(everything) / rps(floor_total(floor)):.2f}x"
        print(
            f"| {server.label} | {server.stack} | {everything.n_requests} | "
            f"{len(everything.accepted_ids)} | "
            f"{rps(everything):.1f} | {p50:.1f} | {p99:.1f} | {cpu_ms(everything):.2f} | "
            f"{errors_of(everything.statuses)} "
            f"| {per_round} | {overall} |"
        )
        stored = stored_ids(server.database_url, server.table)
        accepted = everything.accepted_ids + server.warmup_ids
        lost = set(accepted) - set(stored)
        unacknowledged = set(stored) - set(accepted)
        duplicates = len(accepted) - len(set(accepted))
        server_failed = bool(lost or unacknowledged or duplicates)
        failed |= server_failed
        server.table = (
            f"{len(stored)} rows for {len(accepted)} accepted ids (warm-up included): lost "
            f"{len(lost)}, stored unacknowledged {len(unacknowledged)}, duplicates {duplicates}"
        )
    print()
    for server in servers:
        print(f"database check, {server.label}: {server.table}")
        for results in server.phases:
            for status, example in results.examples.items():
                print(f"  {status}: {example}")
    databases.drop_all()
    if not args.data_dir:
        shutil.rmtree(data_dir, ignore_errors=True)
    return 1 if failed else 0


def floor_total(floor: Server) -> Results:
    total = Results()
    for results in floor.phases:
        total.statuses.update(results.statuses)
        total.wall_s += results.wall_s
    return total


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


if __name__ == "__main__":
    raise SystemExit(main())
