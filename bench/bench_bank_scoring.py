"""Score one clip against a whole HMM bank: hmmlearn loop vs numpy vs compiled.

A 10 s clip at 15 fps (150 frames) of 60 feature dims, against left-to-right banks of 20-state
Gaussian HMMs with random but valid parameters (built with `HMMBank.from_arrays`), float64.
Prints one table: bank size, implementation, median ms, speed-up over the hmmlearn loop and the
largest relative difference from it; then the FLOP floor (emission matmul + forward pass at this
machine's measured GEMM rate) as the best possible speed-up.

    .venv/bin/python bench/bench_bank_scoring.py                 # as the environment is
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE .venv/bin/python bench/bench_bank_scoring.py

OpenBLAS picks its kernel from OPENBLAS_CORETYPE when set; the header line shows the kernel it
runs (threadpoolctl) so the two runs can be compared.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import numpy as np
from threadpoolctl import threadpool_info

from app.learning.hmm_bank import HMMBank

IMPLEMENTATIONS = ("hmmlearn", "numpy", "compiled")


def random_bank(
    n_symbols: int, n_states: int, n_features: int, rng: np.random.Generator
) -> HMMBank:
    """Left-to-right bank: stay 0.6-0.95, means N(0, 1), variances U(0.2, 1.5)."""
    startprob = np.zeros((n_symbols, n_states))
    startprob[:, 0] = 1.0
    stay = rng.uniform(0.6, 0.95, size=(n_symbols, n_states))
    stay[:, -1] = 1.0
    transmat = np.zeros((n_symbols, n_states, n_states))
    idx = np.arange(n_states)
    transmat[:, idx, idx] = stay
    transmat[:, idx[:-1], idx[1:]] = 1.0 - stay[:, :-1]
    arrays = {
        "startprob": startprob,
        "transmat": transmat,
        "means": rng.standard_normal((n_symbols, n_states, n_features)),
        "covars": rng.uniform(0.2, 1.5, size=(n_symbols, n_states, n_features)),
    }
    return HMMBank.from_arrays(arrays)


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        fn()
        times.append(time.perf_counter() - began)
    return float(np.median(times)) * 1e3


def gemm_rate(n: int = 2000, repeats: int = 5) -> float:
    """Best observed float64 GEMM rate in FLOP/s (square n x n matrices)."""
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((n, n)), rng.standard_normal((n, n))
    a @ b
    best = min(_timed(lambda: a @ b) for _ in range(repeats))
    return 2.0 * n**3 / best


def _timed(fn: Callable[[], object]) -> float:
    began = time.perf_counter()
    fn()
    return time.perf_counter() - began


def flops(n_frames: int, n_features: int, n_symbols: int, n_states: int) -> tuple[float, float]:
    """FLOPs of the emission matmul and of the banded log-space forward pass.

    Matmul: (n_frames, 2F + 1) @ (2F + 1, n_symbols * n_states), 2 FLOPs per multiply-add.
    Forward: per frame, symbol and state two adds for the two incoming terms, one for their
    log-sum (counting exp/log1p as one FLOP each: 3) and one for the emission: 6.
    """
    cells = n_symbols * n_states
    return 2.0 * n_frames * (2 * n_features + 1) * cells, 6.0 * n_frames * cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[700, 2000])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--features", type=int, default=60)
    parser.add_argument("--states", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=15, help="timed calls of numpy/compiled")
    parser.add_argument("--hmmlearn-repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    env = {k: os.environ.get(k, "<unset>") for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} cpus, "
        f"load average {os.getloadavg()[0]:.2f} at start"
    )
    print(f"env: {env}")
    for b in blas:
        print(
            f"BLAS: {b['internal_api']} {b.get('version')} kernel={b.get('architecture')} "
            f"threads={b['num_threads']}"
        )
    # Measured before and after the timings, best of both: the machine is shared, and a
    # neighbour's burst during one measurement would make the floor look lower than it is.
    rate = gemm_rate()

    rng = np.random.default_rng(args.seed)
    X = rng.standard_normal((args.frames, args.features))
    # numba warm-up, excluded from every timing below: compiles the kernels or loads them
    # from numba's on-disk cache (app/learning/__pycache__).
    began = time.perf_counter()
    from app.learning import _kernels

    random_bank(2, args.states, args.features, rng).score(X)
    warm_up = time.perf_counter() - began
    stats = _kernels.forward_log.stats
    how = "loaded from cache" if stats.cache_hits else "compiled"
    print(f"numba warm-up: {warm_up * 1e3:.0f} ms (kernels {how})")
    repeats = {"hmmlearn": args.hmmlearn_repeats, "numpy": args.repeats, "compiled": args.repeats}
    rows = []
    floors = []
    for n_symbols in args.sizes:
        bank = random_bank(n_symbols, args.states, args.features, rng)
        # Warm-up, excluded from the timings: builds the hmmlearn models, compiles the numba
        # kernel (or loads it from numba's cache), touches the buffers.
        warm = {}
        for impl in IMPLEMENTATIONS:
            warm[impl] = _timed(lambda b=bank, impl=impl: b.score(X, implementation=impl)) * 1e3
        reference = bank.score(X, implementation="hmmlearn")
        base_ms = None
        for impl in IMPLEMENTATIONS:
            ms = median_ms(lambda b=bank, i=impl: b.score(X, implementation=i), repeats[impl])
            got = bank.score(X, implementation=impl)
            rel = float(np.max(np.abs(got - reference) / np.abs(reference)))
            base_ms = ms if impl == "hmmlearn" else base_ms
            rows.append((n_symbols, impl, ms, base_ms / ms, rel, warm[impl]))
        matmul, forward = flops(args.frames, args.features, n_symbols, args.states)
        floors.append((n_symbols, matmul, forward, 0.0, 0.0))  # filled in at the end

    rate = max(rate, gemm_rate())
    for i, (n_symbols, matmul, forward, _, _) in enumerate(floors):
        floor_ms = (matmul + forward) / rate * 1e3
        base_ms = next(r[2] for r in rows if r[0] == n_symbols and r[1] == "hmmlearn")
        floors[i] = (n_symbols, matmul, forward, floor_ms, base_ms / floor_ms)
    print(f"peak GEMM (2000x2000 float64, best of 5, before and after): {rate / 1e9:.1f} GFLOP/s")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    print()
    print(
        f"{args.frames} frames x {args.features} dims, {args.states}-state left-to-right, float64"
    )
    print(
        "| bank | implementation | median ms | speed-up vs hmmlearn | max rel diff "
        "| first call ms |"
    )
    print("|---:|---|---:|---:|---:|---:|")
    for n_symbols, impl, ms, speedup, rel, first in rows:
        print(f"| {n_symbols} | {impl} | {ms:.2f} | {speedup:.1f}x | {rel:.1e} | {first:.0f} |")
    print()
    print(
        "| bank | matmul GFLOP | forward GFLOP | floor ms at peak GEMM | best possible speed-up |"
    )
    print("|---:|---:|---:|---:|---:|")
    for n_symbols, matmul, forward, floor_ms, best in floors:
        print(
            f"| {n_symbols} | {matmul / 1e9:.3f} | {forward / 1e9:.3f} | {floor_ms:.2f} | "
            f"{best:.0f}x |"
        )


if __name__ == "__main__":
    main()
