"""One model in memory for every process: RSS, PSS and USS of 1, 2 and 4 processes serving one
large model, its arrays memory-mapped from the model file or copied into each process.

The model: a describer trained as `bench/bench_describe.py` trains one (generated pose
sequences, one symbol per segment, sentences from a small grammar, 3 EM iterations), in the
paper's bank shape (20 states, PCA-whitened features without reduction), with ``--symbols``
symbols (15,000 by default: the size of HumanML3D). It is trained once and kept at ``--model``
(delete the file to retrain).

For each mode and each process count N, N fresh processes each load the model
(`load_trained_model`, as a web process does on its first describe) and describe a 10 s
generated walk ``--describes`` times; then, while all N are alive, the parent reads each one's
``/proc/<pid>/smaps_rollup``:

- RSS: resident pages, shared file pages included (each process counts the page cache pages
  it has touched, although they are in memory once);
- PSS: RSS with each shared page divided among the processes that map it; the sum over the N
  processes is what they occupy together;
- USS: pages private to the process (``Private_Clean + Private_Dirty``).

"added per extra process" is (sum of PSS with N processes - PSS of one) / (N - 1): what the
machine pays for one more web process. Baselines in the same run: ``copy``
(`load_model(mmap=False)`: every array read into the process, as before version 3 files), and
``floor``: the same processes serving a model of ``--floor-symbols`` symbols (200: big enough
for the compiled scoring kernels, so the interpreter, numpy, numba and the app are counted
there too); "model's share" subtracts the floor's added memory.

    .venv/bin/python bench/bench_model_memory.py [--symbols 15000] [--processes 1 2 4]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CHILD = r"""
import json, sys, time
import numpy as np
from app.demo.synthetic import make_motion
from app.training import describing, model_file, trained_model

path, mode, describes = sys.argv[1], sys.argv[2], int(sys.argv[3])
if mode in ("copy", "floor-copy"):
    load = model_file.load_model
    model_file.load_model = lambda p, **kw: load(p, mmap=False)
    trained_model.load_model = model_file.load_model
motion = make_motion("walk", rng=np.random.default_rng(1), duration_s=10.0)
started = time.perf_counter()
model = trained_model.load_trained_model(path)
load_s = time.perf_counter() - started
times = []
for _ in range(describes):
    t0 = time.perf_counter()
    describing.describe_motion(model, motion, k=5)
    times.append(time.perf_counter() - t0)
print(json.dumps({"load_s": load_s, "first_ms": times[0] * 1e3,
                  "p50_ms": float(np.median(times[1:] or times)) * 1e3}), flush=True)
sys.stdin.read()  # stay alive (and mapped) until the parent has measured
"""


def train_model_file(path: Path, n_symbols: int) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    from bench_describe import training_data

    from app.demo.synthetic import make_motion
    from app.learning.describer_config import PRESETS
    from app.motion.features import FeatureConfig, extract_features
    from app.training.dataset import PairsSegment
    from app.training.trained_model import save_trained_model, train_model

    rng = np.random.default_rng(0)
    motion = make_motion("walk", rng=rng, duration_s=10.0)
    n_dims = extract_features(motion, FeatureConfig()).shape[1]
    features, sentences = training_data(n_symbols, n_dims, rng)
    segments = [PairsSegment(f"s{i}.bvh", None, None, s) for i, s in enumerate(sentences)]
    config = PRESETS["default"].replace(
        grouping="per-segment", n_iter=3, n_states=20, pca_components=None, front_end="pca"
    )
    started = time.perf_counter()
    model = train_model(segments, features, config, FeatureConfig(), n_jobs=2, progress=True)
    save_trained_model(path, model)
    print(
        f"trained {model.describer.n_symbols} symbols in {time.perf_counter() - started:.0f} s, "
        f"{path.stat().st_size / 1e6:.0f} MB file"
    )


def rollup(pid: int) -> dict[str, float]:
    """MB of Rss, Pss and private pages of a process."""
    fields: dict[str, float] = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
        name, value, *_ = line.split()
        fields[name.rstrip(":")] = int(value) / 1024
    return {
        "rss": fields["Rss"],
        "pss": fields["Pss"],
        "uss": fields["Private_Clean"] + fields["Private_Dirty"],
    }


def run(path: Path, mode: str, n: int, describes: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    children = [
        subprocess.Popen(
            [sys.executable, "-c", CHILD, str(path), mode, str(describes)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(n)
    ]
    try:
        reports = []
        for child in children:
            assert child.stdout is not None
            line = child.stdout.readline()
            if not line:
                raise SystemExit(f"a {mode} process died before reporting")
            reports.append(json.loads(line))
        memory = [rollup(child.pid) for child in children]
    finally:
        for child in children:
            if child.stdin:
                child.stdin.close()
            child.wait(timeout=60)
    return {
        "load_s": max(r["load_s"] for r in reports),
        "first_ms": float(np.median([r["first_ms"] for r in reports])),
        "p50_ms": float(np.median([r["p50_ms"] for r in reports])),
        "rss": float(np.mean([m["rss"] for m in memory])),
        "uss": float(np.mean([m["uss"] for m in memory])),
        "pss_sum": float(np.sum([m["pss"] for m in memory])),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--symbols", type=int, default=15000)
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--describes", type=int, default=10)
    parser.add_argument("--floor-symbols", type=int, default=200)
    parser.add_argument("--modes", nargs="+", default=["floor", "copy", "mmap"])
    args = parser.parse_args()
    path = args.model or Path(f"/tmp/motionscribe-bench-{args.symbols}.msm")
    floor_path = Path(f"/tmp/motionscribe-bench-{args.floor_symbols}.msm")
    for model, n_symbols in ((path, args.symbols), (floor_path, args.floor_symbols)):
        if not model.exists():
            train_model_file(model, n_symbols)
    print(
        f"model {path} ({path.stat().st_size / 1e6:.0f} MB), {os.cpu_count()} cpus, "
        f"load average {os.getloadavg()[0]:.2f} at start"
    )
    rows = []
    for mode in args.modes:
        single = None
        for n in args.processes:
            model = floor_path if mode == "floor" else path
            result = run(model, mode, n, args.describes)
            if n == 1:
                single = result["pss_sum"]
            added = (result["pss_sum"] - single) / (n - 1) if n > 1 and single is not None else None
            rows.append((mode, n, result, added))
    print(f"load average {os.getloadavg()[0]:.2f} at the end\n")
    copy_pss = {n: r["pss_sum"] for m, n, r, _ in rows if m == "copy"}
    floor_added = {n: a for m, n, _, a in rows if m == "floor" and a is not None}
    print(
        "| model | arrays | processes | load s (slowest) | first describe ms | describe p50 ms "
        "| RSS MB per process | USS MB per process | PSS MB, all processes "
        "| added per extra process MB | model's share of it MB | PSS vs copy |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for mode, n, r, added in rows:
        symbols = args.floor_symbols if mode == "floor" else args.symbols
        ratio = f"{r['pss_sum'] / copy_pss[n]:.2f}x" if n in copy_pss else "-"
        share = (
            f"{added - floor_added[n]:.0f}"
            if added is not None and n in floor_added and mode != "floor"
            else "-"
        )
        print(
            f"| {symbols} symbols | {'mmap' if mode == 'floor' else mode} | {n} "
            f"| {r['load_s']:.2f} | {r['first_ms']:.0f} | {r['p50_ms']:.1f} "
            f"| {r['rss']:.0f} | {r['uss']:.0f} | {r['pss_sum']:.0f} "
            f"| {'-' if added is None else f'{added:.0f}'} | {share} | {ratio} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
