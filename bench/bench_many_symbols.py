"""Many symbols: recognise clips against a 15,000-symbol HMM bank, full scoring vs prefiltered,
and fit the bank's HMMs on Dask (LocalCluster of 1 and 2 workers, joblib as the baseline).

The bank: one 20-state left-to-right HMM per segment (the paper configuration: per-segment
symbols, PCA-whitened features without reduction, 73 dims) fitted on real motion capture, the
Bandai-Namco set in ../shared/data/bandai-1 (each clip cut in segments of ``--segment-s``).
Those few hundred fitted HMMs are then replicated to ``--symbols`` (15,000 by default, the size of
HumanML3D's 14,616 motions): each copy takes a random fitted symbol and perturbs it (means moved
by ``--spread`` of a state's standard deviation, variances scaled by up to about 20 %,
self-transition probabilities jittered), so most symbols have close siblings, as a large crowd's
per-segment symbols would. This is NOT 15,000 independent real fits; it says so in the output.

Clips to recognise: real segments (their unperturbed symbol is in the bank, among its perturbed
siblings), real segments played 0.8-1.25x faster or slower with noise added (another
performance), and clips sampled from random symbols of the bank. For each clip: full scoring (the
forward pass over every symbol; the baseline) and prefiltered scoring (`HMMBank.score` with
``shortlist=n``) for several shortlist sizes; p50/p99 ms, the ratio to full scoring, and how
often the prefilter dropped the symbol full scoring ranks first (and any of its top 5).

Fitting: the real segments' HMMs fitted with joblib (n_jobs=1 and 2) and on a Dask
LocalCluster of 1 and 2 worker processes (one thread each), through the same
``HMMBank(scheduler_address=...)`` path that training uses (Settings ``dask_scheduler``);
``--scheduler tcp://host:8786`` fits on a real cluster instead of the LocalClusters.

    .venv/bin/python bench/bench_many_symbols.py
    .venv/bin/python bench/bench_many_symbols.py --scheduler tcp://10.0.0.5:8786
"""

from __future__ import annotations

import argparse
import glob
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from app.learning.hmm_bank import PREFILTER_FRAMES, HMMBank
from app.learning.normalise import PoseNormaliser
from app.motion.bvh import read_bvh
from app.motion.features import FeatureConfig, extract_features

DATA = Path(
    os.environ.get("MOTIONSCRIBE_SHARED_DATA", Path(__file__).parents[1] / "../shared/data")
)


def load(seconds: float = 0.0) -> str:
    return f"load average {os.getloadavg()[0]:.2f}" + (f" after {seconds:.0f} s" if seconds else "")


def real_segments(segment_s: float, max_files: int | None) -> list[np.ndarray]:
    """Features (15 fps) of the Bandai clips, each cut in pieces of ``segment_s`` seconds."""
    files = sorted(glob.glob(str(DATA / "bandai-1" / "*.bvh")))[:max_files]
    if not files:
        raise SystemExit(f"no BVH files in {DATA / 'bandai-1'} (set MOTIONSCRIBE_SHARED_DATA)")
    config = FeatureConfig()
    size = int(round(segment_s * config.fps))
    segments = []
    for path in files:
        features = extract_features(read_bvh(path), config)
        n_pieces = max(1, len(features) // size)
        for piece in np.array_split(features, n_pieces):
            if len(piece) >= 20:
                segments.append(piece)
    return segments


def fit_bank(sequences: list[np.ndarray], n_states: int, n_iter: int, **backend: object) -> HMMBank:
    X = np.concatenate(sequences)
    lengths = np.array([len(s) for s in sequences])
    return HMMBank(n_states, n_iter=n_iter, tol=0.0, min_covar=1e-3, random_state=0, **backend).fit(
        X, lengths, np.arange(len(sequences))
    )


def replicate(base: HMMBank, n_symbols: int, spread: float, rng: np.random.Generator) -> HMMBank:
    """``n_symbols`` symbols: the fitted ones, then perturbed copies of random fitted ones."""
    arrays = base.to_arrays()
    n_base = base.n_symbols_
    source = np.concatenate([np.arange(n_base), rng.integers(0, n_base, n_symbols - n_base)])
    means = arrays["means"][source].copy()
    covars = arrays["covars"][source].copy()
    transmat = arrays["transmat"][source].copy()
    copies = slice(n_base, None)
    means[copies] += spread * np.sqrt(covars[copies]) * rng.standard_normal(means[copies].shape)
    covars[copies] *= np.exp(rng.uniform(-0.2, 0.2, size=covars[copies].shape))
    idx = np.arange(transmat.shape[1])
    stay = transmat[:, idx, idx]
    jitter = np.clip(stay[copies] + rng.uniform(-0.05, 0.05, stay[copies].shape), 0.05, 0.99)
    used = arrays["n_states"][source]
    for k in range(n_base, n_symbols):
        n = int(used[k])
        for j in range(n - 1):  # left-to-right: stay or move on; the last used state absorbs
            transmat[k, j, j], transmat[k, j, j + 1] = (
                jitter[k - n_base, j],
                1 - jitter[k - n_base, j],
            )
    return HMMBank.from_arrays(
        {
            "startprob": arrays["startprob"][source],
            "transmat": transmat,
            "means": means,
            "covars": covars,
            "n_states": used,
        },
        min_covar=1e-3,
    )


def sample(bank: HMMBank, symbol: int, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """A clip drawn from one symbol's HMM."""
    n = int(bank.n_states_[symbol])
    transmat = bank.transmat_[symbol, :n, :n]
    state = int(rng.choice(n, p=bank.startprob_[symbol, :n]))
    frames = []
    for _ in range(n_frames):
        mean, var = bank.means_[symbol, state], bank.covars_[symbol, state]
        frames.append(mean + np.sqrt(var) * rng.standard_normal(mean.shape))
        state = int(rng.choice(n, p=transmat[state]))
    return np.array(frames)


def warped(clip: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Another performance of a clip: 0.8-1.25x its speed, plus noise of 0.3 (whitened units)."""
    n = max(10, int(round(len(clip) / rng.uniform(0.8, 1.25))))
    t = np.linspace(0, len(clip) - 1, n)
    columns = [np.interp(t, np.arange(len(clip)), clip[:, d]) for d in range(clip.shape[1])]
    return np.stack(columns, axis=1) + 0.3 * rng.standard_normal((n, clip.shape[1]))


def percentiles(ms: list[float]) -> tuple[float, float]:
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99))


def timed(fn: Callable[[], np.ndarray]) -> tuple[float, float, np.ndarray]:
    """Wall ms, CPU ms of the whole process (every thread) and the result of ``fn()``."""
    began, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return (time.perf_counter() - began) * 1e3, (time.process_time() - cpu) * 1e3, out


def recognition(
    args: argparse.Namespace, bank: HMMBank, clips: list[tuple[str, np.ndarray]]
) -> None:
    sizes = args.shortlists
    # Warm-up, excluded from the timings: numba kernels, buffers, the prefilter's float32 copy.
    bank.score(clips[0][1])
    for kept in args.states_kept:  # (a merged-states prefilter is built on its first use)
        bank.score(clips[0][1], shortlist=sizes[0], prefilter_states=kept or None)
    full_ms: list[float] = []
    full_cpu: list[float] = []
    rows: dict[tuple[int, int, int], dict[str, list[float]]] = {
        (n, f, k): {"ms": [], "cpu": [], "drop1": [], "drop5": []}
        for n in sizes
        for f in args.frames
        for k in args.states_kept
    }
    kinds: dict[tuple[int, int, int], dict[str, int]] = {key: {} for key in rows}
    for kind, clip in clips:
        ms, cpu, full = timed(lambda c=clip: bank.score(c))
        full_ms.append(ms)
        full_cpu.append(cpu)
        top5 = np.argsort(-full, kind="stable")[:5]
        for n, frames, kept in rows:
            ms, cpu, got = timed(
                lambda c=clip, n=n, f=frames, k=kept: bank.score(
                    c, shortlist=n, prefilter_frames=f, prefilter_states=k or None
                )
            )
            row = rows[(n, frames, kept)]
            row["ms"].append(ms)
            row["cpu"].append(cpu)
            dropped = bool(not np.isfinite(got[top5[0]]))
            row["drop1"].append(dropped)
            row["drop5"].append(float(np.sum(~np.isfinite(got[top5]))))
            if dropped:
                kinds[(n, frames, kept)][kind] = kinds[(n, frames, kept)].get(kind, 0) + 1
            if np.isfinite(got[top5[0]]) and got[top5[0]] != full[top5[0]]:
                assert np.isclose(got[top5[0]], full[top5[0]], rtol=1e-9), "shortlist score"
    base50, base99 = percentiles(full_ms)
    print(
        f"\nRecognise {len(clips)} clips against {bank.n_symbols_} symbols x {bank.n_states} states"
        f" x {bank.n_features_} dims ({load()})\n"
    )
    print(
        "| scoring | shortlist | prefilter frames | prefilter states | p50 ms | p99 ms "
        "| p50 ratio vs full | CPU ms p50 | full top-1 dropped | top-5 symbols dropped |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    print(
        f"| full (every symbol) | - | - | - | {base50:.1f} | {base99:.1f} | 1.00x "
        f"| {np.median(full_cpu):.0f} | - | - |"
    )
    for (n, frames, kept), row in rows.items():
        p50, p99 = percentiles(row["ms"])
        drops = int(sum(row["drop1"]))
        by_kind = ", ".join(f"{k} {v}" for k, v in kinds[(n, frames, kept)].items())
        print(
            f"| prefiltered | {n} | {frames} | {kept or bank.n_states} | {p50:.1f} | {p99:.1f} "
            f"| {base50 / p50:.2f}x "
            f"| {np.median(row['cpu']):.0f} "
            f"| {drops}/{len(clips)} ({drops / len(clips):.1%}){' ' + by_kind if by_kind else ''} "
            f"| {int(sum(row['drop5']))}/{5 * len(clips)} |"
        )


def fitting(args: argparse.Namespace, segments: list[np.ndarray]) -> None:
    runs: list[tuple[str, int, float, HMMBank]] = []

    def run(label: str, workers: int, **backend: object) -> None:
        began = time.perf_counter()
        bank = fit_bank(segments, args.states, args.n_iter, **backend)
        runs.append((label, workers, time.perf_counter() - began, bank))
        print(f"  {label}: {time.perf_counter() - began:.1f} s ({load()})", flush=True)

    print(f"\nFitting {len(segments)} HMMs ({load()} at start)", flush=True)
    run("joblib n_jobs=1", 1, n_jobs=1)
    # The first parallel fit of a process starts loky's workers, which import hmmlearn (~1-2 s);
    # a long-lived process pays that once, so the second fit is the steady state.
    run("joblib n_jobs=2, cold (starts loky workers)", 2, n_jobs=2)
    run("joblib n_jobs=2, warm", 2, n_jobs=2)
    if args.scheduler:
        from distributed import Client

        with Client(args.scheduler) as client:
            n_workers = len(client.scheduler_info()["workers"])
        for state in ("cold", "warm"):
            run(
                f"Dask {args.scheduler} ({n_workers} workers), {state}",
                n_workers,
                scheduler_address=args.scheduler,
            )
    else:
        from distributed import LocalCluster

        for n_workers in (1, 2):
            with LocalCluster(
                n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=":0"
            ) as cluster:
                # Cluster start-up excluded; the client connection is part of each fit. Cold:
                # the workers' first fit imports hmmlearn; warm: a cluster that stays up.
                for state in ("cold", "warm"):
                    run(
                        f"Dask LocalCluster {n_workers} worker{'s' if n_workers > 1 else ''}, "
                        f"{state}",
                        n_workers,
                        scheduler_address=cluster.scheduler_address,
                    )
    reference = runs[0][3].to_arrays()
    serial = runs[0][2]
    dask_one = next(
        (wall for label, w, wall, _ in runs if label.startswith("Dask") and label.endswith("warm")),
        None,
    )
    if args.scheduler:  # a real cluster's workers are compared with one local process
        dask_one = None
    print(
        f"\n{len(segments)} HMMs, {args.states} states, {segments[0].shape[1]} dims, "
        f"{args.n_iter} EM iterations, {sum(len(s) for s in segments)} frames; "
        f"{os.cpu_count()} cpus\n"
    )
    print(
        "| backend | workers | wall s | fits per s | median s per fit (in worker) "
        "| speed-up vs joblib n_jobs=1 | speed-up per worker | same parameters |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for label, workers, wall, bank in runs:
        same = all(
            np.array_equal(bank.to_arrays()[k], v)
            for k, v in reference.items()
            if k != "fit_seconds"
        )
        base = dask_one if label.startswith("Dask") and dask_one is not None else serial
        per_worker = base / wall / workers
        print(
            f"| {label} | {workers} | {wall:.1f} | {len(segments) / wall:.1f} "
            f"| {np.median(bank.fit_seconds_):.3f} | {serial / wall:.2f}x | {per_worker:.2f} "
            f"| {same} |"
        )
    print(
        "\nspeed-up per worker: (1-worker wall / this wall) / workers, against joblib n_jobs=1 for "
        "joblib and against the first warm Dask run (1 worker) for Dask (1.00 = linear)."
    )


def break_even(args: argparse.Namespace, base: HMMBank, clips: list[np.ndarray]) -> None:
    """CPU ms of full scoring vs a shortlist, for banks of ``--break-even`` symbols."""
    rng = np.random.default_rng(args.seed + 1)
    n = args.break_even_shortlist
    print(
        f"\nSmaller banks (replicated the same way): CPU ms p50, full vs shortlist {n} ({load()})\n"
    )
    print("| symbols | full CPU ms p50 | prefiltered CPU ms p50 | ratio |")
    print("|---:|---:|---:|---:|")
    for n_symbols in args.break_even:
        bank = replicate(base, n_symbols, args.spread, rng)
        bank.score(clips[0], shortlist=n)  # warm-up
        full = [timed(lambda c=c, b=bank: b.score(c))[1] for c in clips]
        short = [timed(lambda c=c, b=bank: b.score(c, shortlist=n))[1] for c in clips]
        print(
            f"| {n_symbols} | {np.median(full):.1f} | {np.median(short):.1f} "
            f"| {np.median(full) / np.median(short):.2f}x |"
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--symbols", type=int, default=15_000)
    parser.add_argument("--states", type=int, default=20)
    parser.add_argument("--n-iter", type=int, default=10)
    parser.add_argument("--segment-s", type=float, default=3.0)
    parser.add_argument("--max-files", type=int, default=None, help="Bandai clips to read")
    parser.add_argument("--spread", type=float, default=0.5)
    parser.add_argument("--clips", type=int, default=60, help="clips of each kind to recognise")
    parser.add_argument("--shortlists", type=int, nargs="+", default=[100, 300, 1000])
    parser.add_argument("--frames", type=int, nargs="+", default=[PREFILTER_FRAMES])
    parser.add_argument(
        "--states-kept",
        type=int,
        nargs="+",
        default=[0],
        help="prefilter_states to try (0: every state, the bound)",
    )
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address for the fits")
    parser.add_argument("--no-fit-bench", action="store_true")
    parser.add_argument("--no-recognition", action="store_true")
    parser.add_argument(
        "--break-even",
        type=int,
        nargs="*",
        default=[],
        help="also time full vs prefiltered scoring for banks of these sizes",
    )
    parser.add_argument("--break-even-shortlist", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"{os.cpu_count()} cpus, {load()} at start")

    segments = real_segments(args.segment_s, args.max_files)
    normaliser = PoseNormaliser(remove_sequence_mean=False, n_components=None).fit(segments)
    projected = [normaliser.transform(s) for s in segments]
    began = time.perf_counter()
    base = fit_bank(projected, args.states, args.n_iter, n_jobs=-1)
    print(
        f"fitted {base.n_symbols_} HMMs on real segments ({projected[0].shape[1]} dims) in "
        f"{time.perf_counter() - began:.1f} s; replicating them with perturbations to "
        f"{args.symbols} symbols (not independent fits)"
    )
    if not args.no_recognition:
        bank = replicate(base, args.symbols, args.spread, rng)
        real = [
            ("real", projected[int(i)])
            for i in rng.choice(len(projected), args.clips, replace=False)
        ]
        drawn = [
            ("sampled", sample(bank, int(k), int(rng.integers(30, 90)), rng))
            for k in rng.choice(bank.n_symbols_, args.clips, replace=False)
        ]
        faster_slower = [
            ("warped", warped(projected[int(i)], rng))
            for i in rng.choice(len(projected), args.clips, replace=False)
        ]
        recognition(args, bank, real + faster_slower + drawn)
        del bank
    if args.break_even:
        break_even(args, base, [projected[int(i)] for i in rng.choice(len(projected), 30)])
    if not args.no_fit_bench:
        fitting(args, projected)
    print(f"\n{load()} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
