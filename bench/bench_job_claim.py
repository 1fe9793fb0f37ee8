"""Claim latency of the job queue: the producer's commit to the worker's claim, polling vs NOTIFY.

On a fresh PostgreSQL database (the test server of tests/utils/databases.py, or
``--database-url``), a real :class:`worker.main.Worker` runs in a thread with each queue in turn:
``database`` polling every 1 s (the default ``worker_poll_s``) and every 0.1 s, and ``notify``
(LISTEN/NOTIFY, polling every 1 s as its fallback). For each of ``--jobs`` jobs, one at a time,
the producer enqueues a ``render`` job, commits, and the clock runs from just before the commit to
the moment the job's function starts (the claim and the job thread's start); the next job comes
after a random pause of up to a second, so polling meets jobs at every phase of its interval.

    python bench/bench_job_claim.py [--jobs 25] [--database-url postgresql+psycopg://...]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import psycopg  # noqa: E402
from sqlalchemy import text  # noqa: E402

from app.config import Settings  # noqa: E402
from app.db import make_engine, make_session_factory  # noqa: E402
from app.jobs import queue as job_queue  # noqa: E402
from app.migrate import upgrade  # noqa: E402
from worker.main import Worker  # noqa: E402

CASES = (("database", 1.0), ("database", 0.1), ("notify", 1.0))  # (job_queue, worker_poll_s)
SEED = 20261226


def measure(
    url: str, data_dir: Path, name: str, poll_s: float, n_jobs: int, rng: np.random.Generator
) -> list[float]:
    """Seconds from each job's commit to its function's start, under queue ``name``."""
    engine = make_engine(url)
    queue = job_queue.get_queue(name, url)
    factory = job_queue.bind(make_session_factory(engine), queue)
    started: list[float] = []
    ran = threading.Event()

    def record(session, job) -> None:
        started.append(time.perf_counter())
        ran.set()

    settings = Settings(data_dir=data_dir, database_url=url, worker_poll_s=poll_s)
    worker = Worker(
        session_factory=factory, settings=settings, functions={"render": record}, arguments={}
    )
    thread = threading.Thread(target=worker.run, daemon=True)
    thread.start()
    time.sleep(0.5)  # the worker is idle (and listening) before the first job
    latencies = []
    try:
        for i in range(n_jobs):
            time.sleep(float(rng.uniform(0.0, 1.0)))
            ran.clear()
            with factory() as session:
                job_queue.enqueue(session=session, kind="render", payload={"clip_id": i})
                committed = time.perf_counter()
                session.commit()
            if not ran.wait(30):
                raise RuntimeError(f"{name}: job {i} was not claimed within 30 s")
            latencies.append(started[-1] - committed)
    finally:
        worker.request_stop()
        thread.join(10)
        queue.close()
        engine.dispose()
    return latencies


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=25)
    parser.add_argument("--database-url", default="")
    args = parser.parse_args()

    url, throwaway = args.database_url, False
    if not url:
        from tests.utils.databases import fresh_postgres_database

        url, throwaway = fresh_postgres_database(), True
        if url is None:
            print("no PostgreSQL server answers (see tests/utils/databases.py)")
            return 1
    upgrade(url)
    engine = make_engine(url)
    with engine.connect() as connection:
        server = connection.execute(text("SHOW server_version")).scalar()
    engine.dispose()
    print(
        f"python {platform.python_version()}, psycopg {psycopg.__version__}, PostgreSQL {server}, "
        f"{os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f} at start, seed {SEED}"
    )
    rng = np.random.default_rng(SEED)
    results: dict[tuple[str, float], np.ndarray] = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for name, poll_s in CASES:
                latencies = measure(url, Path(tmp), name, poll_s, args.jobs, rng)
                results[name, poll_s] = np.array(latencies) * 1000.0
    finally:
        if throwaway:
            from tests.utils.databases import drop_postgres_database

            drop_postgres_database(url)
    print(f"load average {os.getloadavg()[0]:.2f} at the end\n")
    notify = float(np.median(results["notify", 1.0]))
    print("| queue | poll s | jobs | median ms | p90 ms | max ms | median vs notify |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for (name, poll_s), ms in results.items():
        print(
            f"| {name} | {poll_s:g} | {len(ms)} | {np.median(ms):.1f} | "
            f"{np.percentile(ms, 90):.1f} | {ms.max():.1f} | {np.median(ms) / notify:.0f}x |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
