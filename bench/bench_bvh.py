"""Memory and time of read_bvh on a large BVH file, against naive baselines in the same run.

Writes a synthetic ~200 MB BVH (26 joints, 6 channels each, like the Bandai rig) into a temporary
directory, then parses it in a fresh subprocess per method and measurement, so each peak RSS is
that method's own high-water mark:

- ``read_bvh``      this module, streaming from the path
- ``parse_bvh``     this module, on bytes already in memory (the text counts towards its peak)
- ``naive``         ``f.read().split()`` of the data block + a list of Python floats + np.array
- ``loadtxt``       ``np.loadtxt`` of the data block (numpy's C reader), with ``--loadtxt``

Columns: wall time, peak RSS above the RSS before parsing (Linux VmHWM, reset through
/proc/self/clear_refs), tracemalloc peak,
and both memory figures as a ratio to the size of the resulting float64 array and to naive.

Run: ``.venv/bin/python bench/bench_bvh.py [--mb 200] [--loadtxt]``  (about a minute at 200 MB)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from app.motion.bvh import Joint, Motion, write_bvh

_CHILD = r"""
import json, sys, time, tracemalloc
import numpy as np
from app.motion import bvh

method, path, trace = sys.argv[1], sys.argv[2], sys.argv[3] == "1"

def status_kib(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])

# Reset the high-water mark (VmHWM) to the current RSS, so the peak below is this method's own.
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")
rss0 = status_kib("VmRSS")

def naive(path):
    with open(path) as f:
        text = f.read()
    lines = text[: text.index("MOTION")].count("\n")
    data = text.split("\n", lines + 3)[-1]
    floats = [float(t) for t in data.split()]
    return np.array(floats)

def loadtxt(path):
    with open(path) as f:
        skip = 0
        for line in f:
            skip += 1
            if line.startswith("Frame Time"):
                break
    return np.loadtxt(path, skiprows=skip)

def parse_bytes(path):
    with open(path, "rb") as f:
        data = f.read()
    return bvh.parse_bvh(data).frames

run = {
    "read_bvh": lambda p: bvh.read_bvh(p).frames,
    "parse_bvh": parse_bytes,
    "naive": naive,
    "loadtxt": loadtxt,
}[method]
if trace:
    tracemalloc.start()
t0 = time.perf_counter()
result = run(path)
seconds = time.perf_counter() - t0
peak = tracemalloc.get_traced_memory()[1] if trace else None
rss = status_kib("VmHWM") - rss0
result = np.asarray(result)
print(json.dumps({"seconds": seconds, "rss_kib": rss, "trace_peak": peak,
                  "array_bytes": int(result.nbytes), "size": int(result.size)}))
"""


def make_big_bvh(path: Path, target_mb: float, seed: int = 0) -> tuple[int, int]:
    """Write a BVH of about ``target_mb`` MB; returns (n_frames, n_channels)."""
    rng = np.random.default_rng(seed)
    names = [f"J{i:02d}" for i in range(26)]
    parents = [-1] + [int(rng.integers(0, i)) for i in range(1, 26)]
    channels = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    joints = tuple(
        Joint(name, parent, rng.normal(0, 10, 3), channels)
        for name, parent in zip(names, parents, strict=True)
    )
    n_channels = 6 * len(joints)
    offsets = tuple(range(0, n_channels, 6))
    block_rows = 2000
    block = rng.normal(0, 60, (block_rows, n_channels))
    sample = Motion(joints, 1 / 30, block, offsets)
    text = write_bvh(sample, precision=8)
    head, rows = text.split("Frames: ", 1)
    rows_text = rows.split("\n", 2)[2]
    n_blocks = max(1, round(target_mb * 1e6 / len(rows_text)))
    n_frames = n_blocks * block_rows
    with open(path, "w") as f:
        f.write(f"{head}Frames: {n_frames}\nFrame Time: {1 / 30:.8f}\n")
        for _ in range(n_blocks):
            f.write(rows_text)
    return n_frames, n_channels


def measure(method: str, path: Path, trace: bool) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, method, str(path), "1" if trace else "0"],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mb", type=float, default=200.0, help="size of the synthetic file")
    parser.add_argument("--loadtxt", action="store_true", help="also time np.loadtxt")
    parser.add_argument("--no-trace", action="store_true", help="skip the tracemalloc runs")
    args = parser.parse_args()
    methods = ["read_bvh", "parse_bvh", "naive"] + (["loadtxt"] if args.loadtxt else [])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.bvh"
        n_frames, n_channels = make_big_bvh(path, args.mb)
        size_mb = path.stat().st_size / 1e6
        array_mb = n_frames * n_channels * 8 / 1e6
        print(f"file {size_mb:.0f} MB, {n_frames} frames x {n_channels} channels")
        print(f"float64 result {array_mb:.0f} MB\n")
        rows = {}
        for method in methods:
            timing = measure(method, path, trace=False)
            assert timing["size"] == n_frames * n_channels, (method, timing)
            traced = None if args.no_trace else measure(method, path, trace=True)["trace_peak"]
            rows[method] = (timing["seconds"], timing["rss_kib"] * 1024 / 1e6, traced)
    naive_rss, naive_trace = rows["naive"][1], rows["naive"][2]
    header = (
        f"{'method':<10} {'time s':>7} {'MB/s':>6} {'peak RSS MB':>12} {'x array':>8} "
        f"{'x naive':>8} {'tracemalloc MB':>15} {'x naive':>8}"
    )
    print(header)
    print("-" * len(header))
    for method, (seconds, rss_mb, traced) in rows.items():
        traced_mb = "-" if traced is None else f"{traced / 1e6:.0f}"
        traced_ratio = "-" if traced is None else f"{traced / naive_trace:.2f}"
        print(
            f"{method:<10} {seconds:>7.2f} {size_mb / seconds:>6.0f} {rss_mb:>12.0f} "
            f"{rss_mb / array_mb:>8.2f} {rss_mb / naive_rss:>8.2f} {traced_mb:>15} "
            f"{traced_ratio:>8}"
        )


if __name__ == "__main__":
    main()
