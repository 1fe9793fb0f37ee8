"""Model drafts: what training should make of sentences that are accepted model drafts.

When the annotate page offers the model's sentence (draft mode ``always`` or ``after-typing``),
some annotators accept it instead of writing their own. This benchmark simulates that on data
whose sentences are known in advance, and compares the training policies of
``app.training.dataset.DRAFT_POLICIES`` with the crowd that saw no drafts:

1. a first model is trained on ``--seed-share`` of the pool clips with all their sentences (the
   crowd before drafts were turned on);
2. it drafts each of the other pool clips (its top sentence for the clip, as the uncertainty job
   stores it);
3. on those clips each held-back crowd sentence is replaced, with probability ``--accept``, by
   the draft (an accepted draft, provenance ``draft-accepted``); the rest stay typed;
4. the final model is trained on everything with each policy (``exclude``, ``once``,
   ``include``) and, as the reference, on the crowd's own sentences (``no drafts``); label acc
   and acc@1 are measured on the test clips.

Data sets: crowd-kit (the real crowd's sentences for Bandai-1, its published split) and simulated
Bandai-1 (styles angry, old, childish and feminine held out). The model is bench_active's
``default`` without calibration folds. Also printed: how often the first model's draft said what
the clip's own crowd said (its meaning among theirs): the better the drafts, the less harm in
counting them.

    python bench/bench_drafts.py [--seeds 3] [--accept 0.5] [--seed-share 0.4] [--only crowd]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))

from bench_active import data_sets, train_and_score, without_sentences  # noqa: E402

from app.motion.features import FeatureConfig  # noqa: E402
from app.training import trained_model  # noqa: E402
from app.training.dataset import (  # noqa: E402
    DRAFT_ACCEPTED,
    DRAFT_POLICIES,
    PairsSegment,
    load_segment_features,
)

REFERENCE = "no drafts"


def one_seed(
    pool: list[PairsSegment],
    test: list[PairsSegment],
    pool_features: list[np.ndarray],
    test_features: list[np.ndarray],
    seed: int,
    accept: float,
    seed_share: float,
) -> tuple[dict[str, tuple[float, float]], float, float]:
    """{policy: (label acc, acc@1)}, the share of sentences that were accepted drafts, and the
    share of drafts that said what the clip's own crowd said."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(pool))
    n_first = max(2, int(round(seed_share * len(pool))))
    first, later = sorted(order[:n_first]), sorted(order[n_first:])
    models: list[trained_model.TrainedModel] = []
    train_and_score(
        [pool[i] for i in first],
        test,
        [pool_features[i] for i in first],
        test_features,
        seed,
        kept=models,
    )
    describer = models[0].describer
    drafts = {}
    agrees = []
    for i in later:
        description = describer.describe(pool_features[i], 1)
        drafts[i] = description.sentences[0][0] if description.sentences else None
        said = {describer.meaning(s) for s in pool[i].sentences}
        agrees.append(drafts[i] is not None and describer.meaning(drafts[i]) in said)
    # Who accepted the draft: decided once per sentence, the same for every policy.
    accepted = {
        i: [drafts[i] is not None and rng.random() < accept for _ in pool[i].sentences]
        for i in later
    }
    n_sentences = sum(len(pool[i].sentences) for i in later)
    n_accepted = sum(sum(flags) for flags in accepted.values())
    results = {}
    for policy in (REFERENCE, *DRAFT_POLICIES):
        train, features = [], []
        for i in range(len(pool)):
            segment = without_sentences(pool[i])
            annotators = pool[i].annotators or [""] * len(pool[i].sentences)
            for j, (sentence, who) in enumerate(zip(pool[i].sentences, annotators, strict=True)):
                if policy != REFERENCE and i in accepted and accepted[i][j]:
                    segment.add_row(
                        str(drafts[i]), who or f"crowd-{j}", DRAFT_ACCEPTED, "1", policy
                    )
                else:
                    segment.add(sentence, who or f"crowd-{j}")
            if segment.sentences:
                train.append(segment)
                features.append(pool_features[i])
        results[policy] = train_and_score(train, test, features, test_features, seed)
    return results, n_accepted / max(1, n_sentences), float(np.mean(agrees)) if agrees else 0.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--accept", type=float, default=0.5, help="P(an annotator accepts)")
    parser.add_argument("--seed-share", type=float, default=0.4, help="pool share before drafts")
    parser.add_argument("--only", choices=["crowd", "simulated"], action="append")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name, pool, test, clips in data_sets(args.data, args.only, Path(tmp)):
            started = time.perf_counter()
            pool_features = load_segment_features(pool, clips, FeatureConfig())
            test_features = load_segment_features(test, clips, FeatureConfig())
            per_seed = []
            shares, agreements = [], []
            for seed in range(args.seeds):
                results, share, agree = one_seed(
                    pool,
                    test,
                    pool_features,
                    test_features,
                    seed,
                    args.accept,
                    args.seed_share,
                )
                per_seed.append(results)
                shares.append(share)
                agreements.append(agree)
            print(
                f"\n## {name}: {len(pool)} pool clips, {len(test)} test; drafts accepted with "
                f"P={args.accept:g} after {args.seed_share:.0%} of the pool: "
                f"{np.mean(shares):.0%} of the later sentences are accepted drafts; the first "
                f"model's draft said the clip's crowd's meaning for {np.mean(agreements):.0%} "
                f"of clips ({args.seeds} seeds, {time.perf_counter() - started:.0f} s)\n"
            )
            reference = np.mean([r[REFERENCE][0] for r in per_seed])
            print("| training on | label acc (per seed) | mean | vs no drafts | acc@1 mean |")
            print("|---|---|---|---|---|")
            for policy in (REFERENCE, *DRAFT_POLICIES):
                labels = [r[policy][0] for r in per_seed]
                top1 = [r[policy][1] for r in per_seed]
                print(
                    f"| {policy} | {' / '.join(f'{x:.2f}' for x in labels)} | "
                    f"{np.mean(labels):.3f} | {np.mean(labels) / max(reference, 1e-9):.2f} | "
                    f"{np.mean(top1):.3f} |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
