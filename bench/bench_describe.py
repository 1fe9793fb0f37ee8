"""Describe end to end, model in memory and clip parsed: features -> symbols -> k sentences.

A 600-symbol describer is trained on generated data (random pose sequences, one symbol per
segment, sentences from a small grammar), then a 10 s generated walk is described repeatedly.
Baseline in the same run: the same describe with the bank scored by the loop over hmmlearn
models. Prints p50/p99 per stage and the ratio.

    python bench/bench_describe.py [--symbols 600] [--repeats 50]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from app.demo.synthetic import make_motion
from app.learning._recognise import model_input
from app.learning.describer import Describer
from app.learning.describer_config import PRESETS
from app.motion.features import FeatureConfig, extract_features

VERBS = ("walks", "runs", "waves", "bows", "kicks", "jumps", "turns", "squats", "punches", "steps")
MANNERS = ("forward", "backward", "slowly", "quickly", "to the left", "to the right", "twice")


def training_data(n_symbols: int, n_dims: int, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    features, sentences = [], []
    for i in range(n_symbols):
        n_frames = int(rng.integers(60, 150))
        drift = rng.normal(size=n_dims)
        features.append(np.cumsum(rng.normal(size=(n_frames, n_dims)) * 0.1, axis=0) + drift)
        verb, manner = VERBS[i % len(VERBS)], MANNERS[(i // len(VERBS)) % len(MANNERS)]
        sentences.append([f"a person {verb} {manner}", f"he {verb} {manner} number {i}"])
    return features, sentences


def percentiles(seconds: list[float]) -> tuple[float, float]:
    return float(np.percentile(seconds, 50) * 1e3), float(np.percentile(seconds, 99) * 1e3)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--symbols", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    motion = make_motion("walk", rng=rng, duration_s=10.0)
    n_dims = extract_features(motion, FeatureConfig()).shape[1]
    features, sentences = training_data(args.symbols, n_dims, rng)
    config = PRESETS["default"].replace(grouping="per-segment", n_iter=3)
    started = time.perf_counter()
    describer = Describer(config, n_jobs=2).fit(features, sentences)
    print(f"trained {describer.n_symbols} symbols in {time.perf_counter() - started:.1f} s")

    def describe_once(implementation: str) -> dict[str, float]:
        t0 = time.perf_counter()
        x = extract_features(motion, FeatureConfig())
        t1 = time.perf_counter()
        log_likelihoods = describer.bank.score(
            model_input(x, describer.normaliser, describer.config, describer.fps),
            implementation=implementation,
        )
        t2 = time.perf_counter()
        # What describe does after the bank: fused posterior, meaning evidence, the sentences.
        descriptor = describer._descriptor(x)
        posterior = describer._posterior(log_likelihoods, x, descriptor)
        evidence = describer._evidence(posterior, descriptor)
        describer._consensus(posterior, evidence, 5, None)
        t3 = time.perf_counter()
        return {"features": t1 - t0, "bank": t2 - t1, "sentences": t3 - t2, "total": t3 - t0}

    rows = {}
    for implementation in ("hmmlearn", "compiled"):
        describe_once(implementation)  # warm-up: numba compile, caches
        runs = [describe_once(implementation) for _ in range(args.repeats)]
        rows[implementation] = {stage: percentiles([r[stage] for r in runs]) for stage in runs[0]}
    print(f"\nDescribe a 10 s clip, {describer.n_symbols} symbols, k=5, {args.repeats} runs\n")
    print(
        "| bank scoring | features p50 ms | bank p50 ms | sentences p50 ms | total p50 ms"
        " | total p99 ms | speed-up (p50) |"
    )
    print("|---|---|---|---|---|---|---|")
    base = rows["hmmlearn"]["total"][0]
    for implementation, row in rows.items():
        print(
            f"| {implementation} | {row['features'][0]:.1f} | {row['bank'][0]:.1f} | "
            f"{row['sentences'][0]:.1f} | {row['total'][0]:.1f} | {row['total'][1]:.1f} | "
            f"{base / row['total'][0]:.1f}x |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
