"""Describe over HTTP: ``POST /api/v1/describe`` on a live uvicorn server, 600-symbol model.

A 600-symbol describer is trained on generated data (one symbol per segment, 3 EM iterations,
as bench/bench_describe.py does), saved as the active model version of a fresh SQLite data
directory, and a uvicorn server (no worker) is started on a free localhost port. A 10 s
generated walk (BVH text) is posted N times with a bearer token over one keep-alive connection,
then from several threads at once. Baseline in the same run: the same service call in-process
(``runs.describe_upload``: active-version lookup, parse, features, describe; no HTTP), and the
describe of the already parsed motion. Prints p50/p99 latency and the ratios.

    python bench/bench_describe_http.py [--symbols 600] [--requests 200] [--concurrency 4]
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from bench_describe import training_data  # the same generated data (bench/ is on sys.path)

from app.config import Settings
from app.db import make_engine, make_session_factory
from app.demo.synthetic import make_clip
from app.learning.describer import Describer
from app.learning.describer_config import PRESETS
from app.migrate import upgrade
from app.motion.bvh import parse_bvh
from app.motion.features import FeatureConfig, extract_features
from app.training import describing, serving, trained_model
from app.training import versions as version_service
from app.training.models import ModelVersion
from app.users import service as user_service


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def percentiles(seconds: list[float]) -> tuple[float, float]:
    return float(np.percentile(seconds, 50) * 1e3), float(np.percentile(seconds, 99) * 1e3)


def prepare(
    data_dir: Path, n_symbols: int, clip_text: str, n_users: int
) -> tuple[Settings, list[str]]:
    """A data directory with a migrated database, a token for each of ``n_users`` users (the
    service runs one describe a user at a time) and an active 600-symbol model."""
    settings = Settings(data_dir=data_dir, database_url="")
    settings.models_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.resolved_database_url)
    n_dims = extract_features(parse_bvh(clip_text), FeatureConfig()).shape[1]
    features, sentences = training_data(n_symbols, n_dims, np.random.default_rng(0))
    config = PRESETS["default"].replace(grouping="per-segment", n_iter=3)
    started = time.perf_counter()
    describer = Describer(config, n_jobs=2).fit(features, sentences)
    print(f"trained {describer.n_symbols} symbols in {time.perf_counter() - started:.1f} s")
    path = trained_model.save_trained_model(
        settings.models_dir / "bench.msm",
        trained_model.TrainedModel(describer, FeatureConfig(), {}),
    )
    engine = make_engine(settings.resolved_database_url)
    with make_session_factory(engine)() as session:
        tokens = []
        for n in range(n_users):
            user = user_service.create(
                session=session, name=f"bench-{n}", role="annotator", password=None
            )
            tokens.append(user_service.issue_token(session=session, user=user))
        session.add(
            ModelVersion(
                path=path.name,
                sha256=version_service.file_sha256(path),
                n_symbols=describer.n_symbols,
                symbol_segments={str(k): [k + 1] for k in range(describer.n_symbols)},
                is_active=True,
            )
        )
        session.commit()
    engine.dispose()
    return settings, tokens


def in_process(settings: Settings, data: bytes, repeats: int) -> dict[str, list[float]]:
    engine = make_engine(settings.resolved_database_url)
    factory = make_session_factory(engine)
    timings: dict[str, list[float]] = {"service": [], "core": []}
    with factory() as session:
        _, model = version_service.load_active_model(
            session=session, models_dir=settings.models_dir
        )  # type: ignore[misc]
    motion = parse_bvh(data)
    for _ in range(3):  # warm-up: numba kernels, caches
        describing.describe_motion(model, motion, k=5)
    for _ in range(repeats):
        t0 = time.perf_counter()
        with factory() as session:
            serving.describe_upload(
                session=session,
                models_dir=settings.models_dir,
                filename="walk.bvh",
                data=data,
                k=5,
            )
        t1 = time.perf_counter()
        describing.describe_motion(model, motion, k=5)
        t2 = time.perf_counter()
        timings["service"].append(t1 - t0)
        timings["core"].append(t2 - t1)
    engine.dispose()
    return timings


def post(client: httpx.Client, url: str, token: str, data: bytes) -> float:
    t0 = time.perf_counter()
    response = client.post(
        url,
        headers={"Authorization": f"Bearer {token}"},
        files={"file": ("walk.bvh", data, "application/octet-stream")},
        data={"k": "5"},
    )
    elapsed = time.perf_counter() - t0
    if response.status_code != 200:
        raise RuntimeError(f"describe answered {response.status_code}: {response.text[:300]}")
    return elapsed


def _client_loop(
    url: str,
    token: str,
    data: bytes,
    n: int,
    latencies: list[float],
    failures: list[BaseException],
    lock: threading.Lock,
) -> None:
    """One client's ``n`` requests on its own connection; a failure is kept for the caller."""
    try:
        with httpx.Client(timeout=120) as client:
            mine = [post(client, url, token, data) for _ in range(n)]
    except Exception as error:  # noqa: BLE001 - raised by the caller after the join
        with lock:
            failures.append(error)
        return
    with lock:
        latencies.extend(mine)


def over_http(
    base: str, tokens: list[str], data: bytes, repeats: int, concurrency: int
) -> tuple[float, dict[int, tuple[list[float], float]]]:
    """First (cold: loads the model) request, then per concurrency (latencies, wall time);
    each concurrent client is another user (``tokens``)."""
    url = f"{base}/api/v1/describe"
    with httpx.Client(timeout=120) as client:
        cold = post(client, url, tokens[0], data)
        for _ in range(5):
            post(client, url, tokens[0], data)
    results: dict[int, tuple[list[float], float]] = {}
    for workers in sorted({1, concurrency}):
        latencies: list[float] = []
        failures: list[BaseException] = []
        lock = threading.Lock()
        n = max(1, repeats // workers)
        threads = [
            threading.Thread(
                target=_client_loop, args=(url, tokens[w], data, n, latencies, failures, lock)
            )
            for w in range(workers)
        ]
        started = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        if failures:
            # A client that failed leaves the others' figures looking better than they are.
            raise RuntimeError(f"{len(failures)} of {workers} clients failed: {failures[0]}")
        results[workers] = (latencies, time.perf_counter() - started)
    return cold, results


def wait_ready(base: str, process: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the server exited with {process.returncode}")
        try:
            if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"the server did not answer /healthz within {timeout_s} s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--symbols", type=int, default=600)
    parser.add_argument("--requests", type=int, default=200)
    parser.add_argument("--concurrency", type=int, default=4)
    args = parser.parse_args()
    clip_text = make_clip("walk", rng=np.random.default_rng(1), duration_s=10.0)
    data = clip_text.encode()
    with tempfile.TemporaryDirectory(prefix="bench-describe-http-") as tmp:
        settings, tokens = prepare(Path(tmp), args.symbols, clip_text, max(1, args.concurrency))
        local = in_process(settings, data, args.requests)
        port = free_port()
        base = f"http://127.0.0.1:{port}"
        env = {k: v for k, v in os.environ.items() if k != "DATABASE_URL"}
        env["MOTIONSCRIBE_DATA_DIR"] = str(settings.data_dir)
        # The bench's clients ask far faster than the per-user limit allows a person to, and
        # the process must hold one describe per client at once.
        env["MOTIONSCRIBE_DESCRIBE_PER_MINUTE"] = str(100 * args.requests)
        env["MOTIONSCRIBE_DESCRIBE_CONCURRENCY"] = str(max(2, args.concurrency))
        server = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "uvicorn",
                "--factory",
                "app.main:create_app",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--log-level",
                "warning",
            ],
            env=env,
        )
        try:
            wait_ready(base, server)
            cold, remote = over_http(base, tokens, data, args.requests, args.concurrency)
        finally:
            server.terminate()
            server.wait(timeout=30)

    size_kb = len(data) / 1024
    print(
        f"\nDescribe a 10 s clip ({size_kb:.0f} KB BVH), {args.symbols} symbols, k=5, "
        f"{args.requests} requests; first HTTP request (loads the model) {cold * 1e3:.0f} ms\n"
    )
    print("| path | clients | p50 ms | p99 ms | requests/s | p50 vs in-process service |")
    print("|---|---|---|---|---|---|")
    base_p50 = percentiles(local["service"])[0]
    for name, seconds in (
        ("describe of the parsed motion (core only)", local["core"]),
        ("in-process service call (lookup + parse + describe)", local["service"]),
    ):
        p50, p99 = percentiles(seconds)
        print(
            f"| {name} | 1 | {p50:.1f} | {p99:.1f} | {1 / np.mean(seconds):.0f} | "
            f"{p50 / base_p50:.2f}x |"
        )
    for workers, (latencies, wall) in remote.items():
        p50, p99 = percentiles(latencies)
        print(
            f"| HTTP POST /api/v1/describe (uvicorn, 1 process) | {workers} | {p50:.1f} | "
            f"{p99:.1f} | {len(latencies) / wall:.0f} | {p50 / base_p50:.2f}x |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
