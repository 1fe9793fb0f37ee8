"""Fit a bank of left-to-right HMMs serially, with joblib workers, and on a local Dask cluster.

Synthetic symbols (each walks through its own 5 poses with noise), 2 sequences of ~150 frames
each per symbol, 60 feature dims, 20 states, Baum-Welch for a fixed number of iterations
(tol=0, so every run does the same work). Prints wall time, seconds per HMM and the speed-up
over n_jobs=1, and checks that every backend gives the same parameters.

    .venv/bin/python bench/bench_hmm_fit.py
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from app.learning.hmm_bank import HMMBank


def synthetic(
    rng: np.random.Generator, n_symbols: int, n_features: int, per_symbol: int, frames: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    parts, lengths, symbols = [], [], []
    for k in range(n_symbols):
        poses = 2.0 * rng.standard_normal((5, n_features))
        for _ in range(per_symbol):
            n = int(rng.integers(frames - 20, frames + 21))
            phase = np.minimum(np.arange(n) * 5 // n, 4)
            parts.append(poses[phase] + 0.5 * rng.standard_normal((n, n_features)))
            lengths.append(n)
            symbols.append(k)
    return np.concatenate(parts), np.array(lengths), np.array(symbols)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--symbols", type=int, default=40)
    parser.add_argument("--per-symbol", type=int, default=2, help="sequences per symbol")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--features", type=int, default=60)
    parser.add_argument("--states", type=int, default=20)
    parser.add_argument("--n-iter", type=int, default=20)
    parser.add_argument("--no-dask", action="store_true")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    X, lengths, symbols = synthetic(rng, args.symbols, args.features, args.per_symbol, args.frames)
    print(
        f"{args.symbols} symbols x {args.per_symbol} sequences of ~{args.frames} frames, "
        f"{args.features} dims, {args.states} states, {args.n_iter} EM iterations; "
        f"{os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f} at start"
    )
    hyper = {"n_iter": args.n_iter, "tol": 0.0, "random_state": 0}

    runs: list[tuple[str, float, HMMBank]] = []

    def timed(label: str, **extra: object) -> None:
        began = time.perf_counter()
        bank = HMMBank(args.states, **hyper, **extra).fit(X, lengths, symbols)
        runs.append((label, time.perf_counter() - began, bank))

    timed("n_jobs=1")
    timed("n_jobs=2 (cold: starts loky workers)", n_jobs=2)
    timed("n_jobs=2 (warm workers)", n_jobs=2)
    if not args.no_dask:
        from distributed import LocalCluster

        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster:
            timed("Dask LocalCluster 2 workers", scheduler_address=cluster.scheduler_address)

    reference = runs[0][2].to_arrays()
    base = runs[0][1]
    print()
    print(
        "| backend | wall s | wall s per HMM | median fit s per HMM (in worker) | speed-up "
        "| same parameters |"
    )
    print("|---|---:|---:|---:|---:|---|")
    for label, wall, bank in runs:
        same = all(
            np.array_equal(bank.to_arrays()[k], v)
            for k, v in reference.items()
            if k != "fit_seconds"
        )
        print(
            f"| {label} | {wall:.2f} | {wall / args.symbols:.3f} | "
            f"{np.median(bank.fit_seconds_):.3f} | {base / wall:.2f}x | {same} |"
        )


if __name__ == "__main__":
    main()
