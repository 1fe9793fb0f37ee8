"""Many clips: /tasks/next, GET /clips and the stats page over a large generated database.

Generates the data by bulk inserts (PostgreSQL: COPY; SQLite: executemany in one transaction),
not through the API: ``--clips`` clips (durations 2-20 s, 95 % rendered), ``--annotators``
annotators writing ``--annotations`` sentences (a few annotators write most of them, as crowds
do; 5 % rejected; times spread over 90 days, the heaviest annotators' last ones within the
recent window), segments with linked sentences on a third of the clips, and skips (some
'broken_video'). The count triggers are dropped for the load and the counts recomputed in one
statement (``app.annotation.clip_counters``), and the search index is built once after the load
(``app.annotation.search_index``), as an operator importing data would.

Then starts ``motionscribe serve --no-worker`` on that database and times, one request at a
time over one keep-alive connection, ``GET /api/v1/tasks/next`` for annotators of every size,
``GET /api/v1/clips`` (first page, a deep page, filters, word search) and ``GET /api/v1/stats``,
against ``GET /healthz`` (one trivial query) in the same run. A baseline in the same run: the
query the task choice ran before (every clip row with its sentence count), timed in-process.

    python bench/bench_tasks.py --backend postgresql --clips 100000 --annotations 1000000
    python bench/bench_tasks.py --backend sqlite --clips 20000 --annotations 200000
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import Engine, make_url

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.annotation import clip_counters as counters  # noqa: E402
from app.annotation import search_index  # noqa: E402
from app.users import counters as user_counters  # noqa: E402

HOST = "127.0.0.1"
ADMIN_URL = os.environ.get(
    "MOTIONSCRIBE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
VERBS = (
    "walks forward", "walks backward", "runs in a circle", "jumps up", "waves the right hand",
    "waves the left hand", "bows", "squats down", "kicks with the right leg", "punches twice",
    "turns around", "steps to the side", "sits down", "stands up", "raises both arms",
    "claps the hands", "throws a ball", "picks something up", "looks around", "stretches",
)  # fmt: skip
MANNERS = (
    "", " slowly", " quickly", " carefully", " happily", " with energy", " and stops",
    " while looking down", " then turns left", " twice", " in a hurry", " like a robot",
)  # fmt: skip
SUBJECTS = ("a person", "he", "she", "someone")


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def motionscribe_command() -> list[str]:
    script = Path(sys.executable).with_name("motionscribe")
    return [str(script)] if script.exists() else [sys.executable, "-m", "app.cli"]


# --- data ---------------------------------------------------------------------------------------
def generate(
    engine: Engine, *, n_clips: int, n_annotations: int, n_annotators: int, seed: int
) -> dict[str, list[tuple]]:  # type: ignore[type-arg]
    """Rows for every table, as tuples in column order (ids assigned here)."""
    rng = np.random.default_rng(seed)
    now = datetime.now(UTC)
    users = [(1, "bench-admin", "admin", None, True, now)]
    users += [(1 + i, f"ann-{i:05d}", "annotator", None, True, now) for i in range(1, n_annotators)]
    annotator_ids = np.arange(2, n_annotators + 1)
    durations = np.round(rng.uniform(2.0, 20.0, n_clips), 3)
    statuses = rng.choice(["ready", "pending", "failed"], size=n_clips, p=[0.95, 0.03, 0.02])
    task_keys = rng.integers(0, 2**31, n_clips)
    clips = []
    for i in range(n_clips):
        digest = hashlib.sha256(f"bench-clip-{seed}-{i}".encode()).hexdigest()
        n_frames = int(durations[i] * 30)
        ready = statuses[i] == "ready"
        clips.append(
            (
                i + 1,
                f"take_{i:06d}.bvh",
                digest,
                "bandai",
                22,
                30.0,
                n_frames,
                n_frames / 30.0,
                f"clips/{digest}.bvh",
                f"videos/{digest}.mp4" if ready else None,
                f"posters/{digest}.jpg" if ready else None,
                str(statuses[i]),
                None,
                1,
                now - timedelta(days=120),
                None,
                0,
                0,
                1.0,
                0,
                int(task_keys[i]),
            )  # fmt: skip
        )
    # Sentences per clip: most clips some, a few many, 5 % none yet.
    weights = rng.pareto(1.5, n_clips) + 1.0
    weights[rng.random(n_clips) < 0.05] = 0.0
    clip_of = rng.choice(n_clips, size=n_annotations, p=weights / weights.sum()) + 1
    # Zipf-like crowd: annotator k writes in proportion to 1/k.
    who_weights = 1.0 / np.arange(1, len(annotator_ids) + 1)
    who = rng.choice(annotator_ids, size=n_annotations, p=who_weights / who_weights.sum())
    age_s = rng.uniform(0, 90 * 86400, n_annotations)
    age_s[who <= 5] = rng.uniform(0, 3600, int((who <= 5).sum()))  # the heaviest: recent work
    status = rng.choice(
        ["pending", "approved", "rejected"], size=n_annotations, p=[0.8, 0.15, 0.05]
    )
    verb = rng.integers(len(VERBS), size=n_annotations)
    manner = rng.integers(len(MANNERS), size=n_annotations)
    subject = rng.integers(len(SUBJECTS), size=n_annotations)
    time_frac = rng.random(n_annotations)
    annotations = []
    for j in range(n_annotations):
        created = now - timedelta(seconds=float(age_s[j]))
        s = SUBJECTS[subject[j]]
        sentence = f"{s} {VERBS[verb[j]]}{MANNERS[manner[j]]}."
        annotations.append(
            (
                j + 1,
                int(clip_of[j]),
                int(who[j]),
                round(float(time_frac[j] * durations[clip_of[j] - 1]), 3),
                s,
                sentence[0].upper() + sentence[1:],
                created,
                created,
                str(status[j]),
                None,
                None,
                None,
            )  # fmt: skip
        )
    # Segments on a third of the clips, each linked to up to 3 of the clip's sentences.
    by_clip: dict[int, list[int]] = {}
    for j in range(n_annotations):
        by_clip.setdefault(int(clip_of[j]), []).append(j + 1)
    segments, links = [], []
    for clip_id in rng.choice(n_clips, size=n_clips // 3, replace=False) + 1:
        n_frames = clips[clip_id - 1][6]
        cut = int(rng.integers(1, n_frames))
        for start, end in ((0, cut), (cut, n_frames)):
            segments.append((len(segments) + 1, int(clip_id), start, end, 1, now, now))
            own = by_clip.get(int(clip_id), [])
            for annotation_id in own[: int(rng.integers(0, 4))]:
                links.append((len(segments), annotation_id))
            by_clip[int(clip_id)] = own[3:]
    skips = []
    for k in range(n_annotations // 50):
        reason = ["unclear", "broken_video", "other", None][int(rng.integers(4))]
        skips.append(
            (
                k + 1,
                int(rng.choice(annotator_ids[:200])),
                int(rng.integers(1, n_clips + 1)),
                0.5,
                reason,
                None,
                now - timedelta(seconds=float(rng.uniform(0, 30 * 86400))),
            )  # fmt: skip
        )
    return {
        "users": users,
        "clips": clips,
        "annotations": annotations,
        "segments": segments,
        "segment_annotations": links,
        "task_skips": skips,
    }


COLUMNS = {
    "users": "id, name, role, password_hash, is_active, created_at",
    "clips": "id, name, sha256, rig, n_joints, fps, n_frames, duration_s, bvh_path, video_path, "
    "poster_path, render_status, render_error, uploaded_by, created_at, reports_cleared_at, "
    "n_annotations, n_usable_annotations, need, annotations_rev, task_key",
    "annotations": "id, clip_id, annotator_id, time_s, subject, sentence, created_at, "
    "updated_at, status, review_reason, reviewed_by, reviewed_at",
    "segments": "id, clip_id, start_frame, end_frame, author_id, created_at, updated_at",
    "segment_annotations": "segment_id, annotation_id",
    "task_skips": "id, annotator_id, clip_id, time_s, reason, comment, created_at",
}


def load(engine: Engine, rows: dict[str, list[tuple]]) -> float:  # type: ignore[type-arg]
    """Bulk insert every table (triggers and search index off), recount, triggers and index
    on; returns seconds."""
    started = time.perf_counter()
    with engine.begin() as connection:
        counters.drop(connection)
        user_counters.drop(connection)
        search_index.drop(connection)  # built once over the loaded rows, as for the counts
        if engine.dialect.name == "postgresql":
            cursor = connection.connection.cursor()
            for table, columns in COLUMNS.items():
                with cursor.copy(f"COPY {table} ({columns}) FROM STDIN") as copy:
                    for row in rows[table]:
                        copy.write_row(row)
            for table in ("users", "clips", "annotations", "segments", "task_skips"):
                connection.execute(
                    text(f"SELECT setval('{table}_id_seq', (SELECT max(id) FROM {table}))")
                )
        else:
            raw = connection.connection.driver_connection
            for table, columns in COLUMNS.items():
                marks = ", ".join("?" * len(columns.split(",")))
                raw.executemany(
                    f"INSERT INTO {table} ({columns}) VALUES ({marks})",
                    [tuple(_sqlite_value(v) for v in row) for row in rows[table]],
                )
        counters.recount(connection)
        counters.install(connection)
        user_counters.recount(connection)
        user_counters.install(connection)
        search_index.install(connection)
    # As autovacuum would have by the time such a table is in use (visibility map, statistics).
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as connection:
        connection.execute(
            text("VACUUM ANALYZE" if engine.dialect.name == "postgresql" else "ANALYZE")
        )
    return time.perf_counter() - started


def _sqlite_value(value: object) -> object:
    # SQLAlchemy stores SQLite datetimes as naive UTC text; match it.
    if isinstance(value, datetime):
        return value.astimezone(UTC).replace(tzinfo=None).isoformat(sep=" ")
    return value


def add_tokens(engine: Engine, user_ids: list[int]) -> dict[int, str]:
    tokens = {uid: f"ms_bench_{uid}_{uuid.uuid4().hex}" for uid in user_ids}
    with engine.begin() as connection:
        for i, (uid, token) in enumerate(tokens.items()):
            connection.execute(
                text(
                    "INSERT INTO api_tokens (id, user_id, name, token_sha256, created_at, revoked)"
                    " VALUES (:id, :uid, 'bench', :digest, :now, false)"
                ),
                {
                    "id": 10_000_000 + i,
                    "uid": uid,
                    "digest": hashlib.sha256(token.encode()).hexdigest(),
                    "now": datetime.now(UTC),
                },
            )
    return tokens


# --- timing -------------------------------------------------------------------------------------
def time_requests(client: httpx.Client, path: str, headers: list[dict[str, str]], n: int) -> list:
    out = []
    for i in range(n):
        started = time.perf_counter()
        response = client.get(path, headers=headers[i % len(headers)])
        out.append(time.perf_counter() - started)
        if response.status_code != 200:
            raise SystemExit(f"GET {path}: {response.status_code} {response.text[:300]}")
    return out


def old_scan_s(engine: Engine, repeats: int) -> list[float]:
    """The query main's task choice ran on every request: each clip with its sentence count."""
    from app.annotation.models import Annotation
    from app.clips.models import Clip

    query = (
        select(Clip, func.count(Annotation.id))
        .outerjoin(Annotation, (Annotation.clip_id == Clip.id) & (Annotation.status != "rejected"))
        .group_by(Clip.id)
        .order_by(Clip.id)
    )
    from sqlalchemy.orm import Session

    out = []
    for _ in range(repeats):
        with Session(engine) as session:
            started = time.perf_counter()
            rows = session.execute(query).all()
            out.append(time.perf_counter() - started)
            assert rows
    return out


def uncertain_choice_s(
    engine: Engine, user_ids: list[int], n: int
) -> list[tuple[str, list[float]]]:
    """The ``uncertain`` strategy's choice (coverage floor, then the most uncertain clips),
    timed in-process after every rendered clip is given an uncertainty as the worker's job
    would leave it. No model is loaded: the choice reads only the stored uncertainties."""
    from datetime import datetime as _datetime

    from sqlalchemy.orm import Session

    from app.annotation import tasks
    from app.annotation.task_candidates import annotator_view
    from app.users.models import User

    with engine.begin() as connection:
        connection.execute(
            text(
                "UPDATE clips SET uncertainty = (id * 7919 % 1000) / 1000.0, "
                "uncertainty_model = 1, uncertainty_symbol = id % 40, "
                "uncertainty_n = n_usable_annotations WHERE render_status = 'ready'"
            )
        )
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as connection:
        connection.execute(text("ANALYZE"))
    rows = []
    for floor in (2, 0):
        policy = tasks.TaskPolicy(strategy="uncertain", coverage_floor=floor)
        out = []
        for i in range(n):
            with Session(engine) as session:
                user = session.get(User, user_ids[i % len(user_ids)])
                assert user is not None
                started = time.perf_counter()
                view = annotator_view(session, user, policy, _datetime.now(UTC))
                chosen = tasks._by_strategy(view, ("ready",), policy, model=object())  # type: ignore[arg-type]
                out.append(time.perf_counter() - started)
                assert chosen is not None
        label = "coverage floor 2, then" if floor else "no floor:"
        rows.append(
            (f"uncertain strategy's choice, in-process ({label} the 32 most uncertain)", out)
        )
    return rows


def row(label: str, seconds: list[float], baseline_p50: float | None) -> str:
    ms = np.asarray(seconds) * 1e3
    p50, p99 = np.percentile(ms, [50, 99])
    ratio = f"{p50 / baseline_p50:.1f}x" if baseline_p50 else "-"
    return f"| {label} | {len(ms)} | {p50:.1f} | {p99:.1f} | {ms.max():.1f} | {ratio} |"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=("sqlite", "postgresql"), default="sqlite")
    parser.add_argument("--clips", type=int, default=20_000)
    parser.add_argument("--annotations", type=int, default=200_000)
    parser.add_argument("--annotators", type=int, default=2_000)
    parser.add_argument("--requests", type=int, default=400, help="per timed row")
    parser.add_argument("--old-repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=20261215)
    parser.add_argument("--keep", action="store_true", help="keep the database afterwards")
    args = parser.parse_args()

    data_dir = Path(tempfile.mkdtemp(prefix="bench-tasks-"))
    pg_name = None
    if args.backend == "postgresql":
        pg_name = f"bench_tasks_{uuid.uuid4().hex[:8]}"
        admin = create_engine(ADMIN_URL, isolation_level="AUTOCOMMIT")
        with admin.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{pg_name}"'))
        admin.dispose()
        url = make_url(ADMIN_URL).set(database=pg_name).render_as_string(hide_password=False)
    else:
        url = f"sqlite:///{data_dir / 'motionscribe.db'}"
    from app.db import make_engine
    from app.migrate import upgrade

    upgrade(url)
    engine = make_engine(url)
    print(
        f"load average {os.getloadavg()[0]:.2f} at start; {args.backend}; seed {args.seed}",
        flush=True,
    )
    started = time.perf_counter()
    rows = generate(
        engine,
        n_clips=args.clips,
        n_annotations=args.annotations,
        n_annotators=args.annotators,
        seed=args.seed,
    )
    generated_s = time.perf_counter() - started
    load_s = load(engine, rows)
    n_rows = sum(len(v) for v in rows.values())
    print(
        f"generated {n_rows:,} rows in {generated_s:.1f} s, loaded in {load_s:.1f} s "
        f"({n_rows / load_s:,.0f} rows/s): {len(rows['clips']):,} clips, "
        f"{len(rows['annotations']):,} annotations, {len(rows['segments']):,} segments, "
        f"{len(rows['segment_annotations']):,} links, {len(rows['task_skips']):,} skips"
    )
    per_user = np.bincount([a[2] for a in rows["annotations"]], minlength=args.annotators + 1)
    del rows
    heavy = [2, 3]  # the two heaviest annotators (recent work, thousands of clips)
    middle = [int(i) for i in np.argsort(per_user)[::-1][50:52]]
    light = [args.annotators - 1, args.annotators]
    tokens = add_tokens(engine, [1, *heavy, *middle, *light])
    print(
        "annotators timed: "
        + ", ".join(f"{uid} ({per_user[uid]:,} sentences)" for uid in [*heavy, *middle, *light])
    )
    old = old_scan_s(engine, args.old_repeats)
    from sqlalchemy.orm import Session

    from app.stats import snapshots

    with Session(engine) as session:  # what the worker's stats job does, timed once
        started = time.perf_counter()
        snapshot = snapshots.compute_snapshot(session=session)
        snapshot_s = time.perf_counter() - started
    print(
        f"stats snapshot (the worker's job): {snapshot_s:.1f} s for "
        f"{snapshot.n_annotations:,} sentences",
        flush=True,
    )

    strategy_rows = uncertain_choice_s(engine, [*heavy, *middle, *light], args.requests)

    port = free_port()
    base = f"http://{HOST}:{port}"
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.update(DATABASE_URL=url, MOTIONSCRIBE_DATA_DIR=str(data_dir))
    server = subprocess.Popen(
        [*motionscribe_command(), "-q", "serve", "--data-dir", str(data_dir)]
        + ["--host", HOST, "--port", str(port), "--no-worker"],
        env=env,
    )
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"{base}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                raise SystemExit("serve did not come up")
            time.sleep(0.3)

        def auth(uid: int) -> dict[str, str]:
            return {"Authorization": f"Bearer {tokens[uid]}"}

        annotators = [auth(u) for u in [*heavy, *middle, *light]]
        admin = [auth(1)]
        n = args.requests
        with httpx.Client(base_url=base, timeout=60) as client:
            for path in ("/api/v1/tasks/next", "/api/v1/clips", "/api/v1/stats"):  # warm up
                time_requests(client, path, admin if "stats" in path else annotators, 3)
            health = time_requests(client, "/healthz", admin, n)
            base_p50 = float(np.median(health)) * 1e3
            results = [
                ("GET /healthz (one SELECT 1; the floor)", health),
                ("GET /api/v1/tasks/next, 6 annotators in turn", None),
            ]
            results[1] = (results[1][0], time_requests(client, "/api/v1/tasks/next", annotators, n))
            for label, group in (("heaviest", heavy), ("middle", middle), ("lightest", light)):
                results.append(
                    (
                        f"GET /api/v1/tasks/next, {label} annotators",
                        time_requests(client, "/api/v1/tasks/next", [auth(u) for u in group], n),
                    )
                )
            listing = [
                ("GET /api/v1/clips (first 100)", "/api/v1/clips"),
                ("GET /api/v1/clips?offset=half", f"/api/v1/clips?offset={args.clips // 2}"),
                ("GET /api/v1/clips?render_status=failed", "/api/v1/clips?render_status=failed"),
                ("GET /api/v1/clips?flagged=true", "/api/v1/clips?flagged=true"),
                ("GET /api/v1/clips?q=robot (word search)", "/api/v1/clips?q=robot"),
                ("GET /api/v1/stats (counts now, the rest from the snapshot)", "/api/v1/stats"),
            ]
            for label, path in listing:
                results.append((label, time_requests(client, path, admin, max(20, n // 10))))
    finally:
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
        engine.dispose()

    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    print()
    print("| request | n | p50 ms | p99 ms | max ms | p50 vs /healthz |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, seconds in results:
        print(row(label, seconds, base_p50))
    print(row("baseline: the task query before (every clip + count), in-process", old, base_p50))
    for label, seconds in strategy_rows:
        print(row(label, seconds, base_p50))
    if not args.keep:
        shutil.rmtree(data_dir, ignore_errors=True)
        if pg_name:
            admin = create_engine(ADMIN_URL, isolation_level="AUTOCOMMIT")
            with admin.connect() as connection:
                connection.execute(text(f'DROP DATABASE IF EXISTS "{pg_name}" WITH (FORCE)'))
            admin.dispose()
    else:
        print(f"kept: {url} (data dir {data_dir})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
