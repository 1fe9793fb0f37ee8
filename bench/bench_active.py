"""Active collection: label accuracy against sentences collected, for each task strategy.

Simulates the crowd loop of ``/tasks/next`` on data whose sentences are known in advance:

- crowd-kit (the real crowd's sentences for Bandai-1; its published split: 124 pool clips of 5
  sentences, 30 test clips), and
- simulated Bandai-1 (scripts/build_pairs_bandai.py; styles angry, old, childish and feminine
  held out as the test set, the other clips are the pool);
- with ``--only crowd-folds``, crowd-kit again over its four style folds (each group of styles of
  bench_accuracy's ``STYLE_FOLDS`` held out in turn as the test set), and their summary.

Each step, the strategy picks a pool clip and the crowd writes one of that clip's held-back
sentences (in a random order per seed); after every ``--batch`` sentences the model is
retrained on what has been collected and label accuracy and acc@1 are measured on the test
clips. The strategies follow the service's rules (``app.annotation.task_scoring``):

- ``least-annotated``: the clip of highest need (fewest sentences per second), ties at random;
- ``random``: any clip with sentences left;
- ``uncertain``: every clip first gets ``--floor`` sentences (fewest first), then, among the
  ``UNCERTAIN_POOL`` clips the latest model is least sure of (``Description.uncertainty``, 1 - its
  top sentence's probability), the best by ``task_scoring.uncertain_score`` (discounted by the
  sentences collected since the model scored it, and away from the motions of the last 3 asks).

The model is ``default`` without the calibration folds (``probability_folds=0``: five times
faster to train; the uncertainty then ranks by the raw evidence, which the calibration maps
monotonically enough for ranking); ``--calibrated`` trains the service's model as it is, with
the folds, the nearest segments' vote they choose a share for, and the calibrated
probabilities. Prints, per data set, the mean and spread over seeds of each strategy's curve,
the area under it (mean label acc over the points), and how many sentences each needs to reach
``least-annotated``'s final label acc; writes the curves as JSON for the chart in
docs/active-learning.md.

    python bench/bench_active.py [--seeds 5] [--batch 31] [--only crowd|simulated|crowd-folds]
        [--calibrated] [--json out.json]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))
sys.path.insert(0, str(REPO / "bench"))

import build_pairs_bandai  # noqa: E402
from bench_accuracy import STYLE_FOLDS, folds_by_style, style_of  # noqa: E402

from app.annotation.task_scoring import (  # noqa: E402
    STRATEGIES,
    UNCERTAIN_POOL,
    need_score,
    uncertain_score,
)
from app.learning.describer import Description  # noqa: E402
from app.learning.describer_config import PRESETS, DescriberConfig  # noqa: E402
from app.motion.descriptors import segment_descriptor  # noqa: E402
from app.motion.features import FeatureConfig  # noqa: E402
from app.training import evaluating, trained_model  # noqa: E402
from app.training.dataset import PairsSegment, load_segment_features, read_pairs  # noqa: E402

CONFIG = PRESETS["default"].replace(probability_folds=0)


@dataclass
class Scored:
    """What the latest model said of each pool clip (the uncertainty job's columns)."""

    uncertainty: np.ndarray
    symbol: np.ndarray
    taken_then: np.ndarray  # sentences each clip had when scored


def pick(
    strategy: str,
    taken: np.ndarray,
    left: np.ndarray,
    durations: np.ndarray,
    scored: Scored | None,
    recent: list[int],
    floor: int,
    rng: np.random.Generator,
    discount: str = "since",
) -> int:
    """The pool clip ``strategy`` asks about next (only clips with sentences ``left``);
    ``recent``: the clips asked about last. ``discount``: how ``uncertain`` discounts a clip's
    uncertainty by its sentences (``since``: the service's, by those since it was scored;
    ``need``: times its need, by all it has)."""
    open_ = np.flatnonzero(left > 0)
    tie = rng.random(len(open_)) * 1e-9  # equal scores go at random
    if strategy == "random":
        return int(rng.choice(open_))
    if strategy == "uncertain":
        sparse = open_[taken[open_] < floor]
        if len(sparse):
            counts = taken[sparse] + rng.random(len(sparse)) * 1e-3
            return int(sparse[np.argmin(counts)])
        if scored is not None:
            pool = open_[np.argsort(-(scored.uncertainty[open_] + tie))[:UNCERTAIN_POOL]]
            recent_symbols = {int(scored.symbol[i]) for i in recent}
            if discount == "need":
                pool = open_  # the need discount ranks every clip
                scores = [
                    float(scored.uncertainty[i]) * need_score(int(taken[i]), float(durations[i]))
                    - (0.25 if int(scored.symbol[i]) in recent_symbols else 0.0)
                    + float(t)
                    for i, t in zip(open_, tie, strict=True)
                ]
                return int(pool[int(np.argmax(scores))])
            scores = [
                uncertain_score(
                    float(scored.uncertainty[i]),
                    int(taken[i] - scored.taken_then[i]),
                    int(scored.symbol[i]) in recent_symbols,
                )
                for i in pool
            ]
            return int(pool[int(np.argmax(scores))])
    need = np.array([need_score(int(taken[i]), float(durations[i])) for i in open_])
    return int(open_[np.argmax(need + tie)])


def config_for(measure: str, calibrated: bool = False) -> DescriberConfig:
    """The bench's model; ``held-out`` needs the calibration folds that describe clips unseen,
    and ``calibrated`` asks for the service's model as it is (the folds, and with them the
    nearest segments' vote and the calibrated probabilities)."""
    return PRESETS["default"] if calibrated or measure == "held-out" else CONFIG


def collect(
    pool: list[PairsSegment],
    test: list[PairsSegment],
    pool_features: list[np.ndarray],
    test_features: list[np.ndarray],
    strategy: str,
    seed: int,
    batch: int,
    floor: int,
    measure: str = "top",
    discount: str = "since",
    density: float = 0.0,
    calibrated: bool = False,
) -> list[tuple[int, float, float]]:
    """One simulated collection: (sentences collected, label acc, acc@1) after every batch;
    ``density`` > 0 weighs each clip's doubt by how typical its motion is of the pool
    (`typicality` ** density)."""
    rng = np.random.default_rng(seed)
    weight = typicality(pool_features) ** density if density else np.ones(len(pool))
    order = [list(rng.permutation(len(s.sentences))) for s in pool]
    taken = np.zeros(len(pool), dtype=int)
    left = np.array([len(s.sentences) for s in pool])
    durations = np.array([float(f.shape[0]) / FeatureConfig().fps for f in pool_features])
    scored: Scored | None = None
    recent: list[int] = []
    curve: list[tuple[int, float, float]] = []
    total = int(left.sum())
    n = 0
    while n < total:
        for _ in range(min(batch, total - n)):
            i = pick(strategy, taken, left, durations, scored, recent, floor, rng, discount)
            recent = [*recent[-2:], i]
            taken[i] += 1
            left[i] -= 1
            n += 1
        collected = [i for i in range(len(pool)) if taken[i] > 0]
        train = []
        for i in collected:
            copy = without_sentences(pool[i])
            for j in order[i][: taken[i]]:
                copy.add(pool[i].sentences[j])
            train.append(copy)
        models: list[trained_model.TrainedModel] = []
        label_acc, acc1 = train_and_score(
            train,
            test,
            [pool_features[i] for i in collected],
            test_features,
            seed,
            models,
            config_for(measure, calibrated),
        )
        curve.append((n, label_acc, acc1))
        described = [models[0].describer.describe(f, 2) for f in pool_features]
        doubts = np.array([doubt(d, measure) for d in described])
        if measure == "committee":
            disagree = [experts_disagree(models[0].describer, f) for f in pool_features]
            doubts = 0.5 * (doubts + np.array(disagree))
        if measure in ("crowd", "crowd-top"):
            # How far the model's reading of the motion is from what the clip's own crowd said
            # so far: a clip whose sentences pull it towards another motion's group.
            said = {i: [pool[i].sentences[j] for j in order[i][: taken[i]]] for i in collected}
            mismatch = np.array(
                [crowd_mismatch(models[0].describer, f, said.get(i, [])) for i, f in
                 enumerate(pool_features)]
            )  # fmt: skip
            doubts = mismatch if measure == "crowd" else 0.5 * (doubts + mismatch)
        held_out = models[0].describer.held_out_uncertainty
        if measure == "held-out" and held_out is not None:
            # A collected clip's doubt as its calibration fold saw it, without its sentences.
            for j, i in enumerate(collected):
                if not np.isnan(held_out[j]):
                    doubts[i] = held_out[j]
        scored = Scored(
            doubts * weight,
            np.array([d.symbols[0][0] if d.symbols else -1 for d in described]),
            taken.copy(),
        )
    return curve


def typicality(features: list[np.ndarray]) -> np.ndarray:
    """Per clip, its mean Gaussian-kernel similarity to the other clips in the standardised
    motion descriptors (bandwidth: the median distance), scaled to a maximum of 1: the
    information density of uncertainty sampling, so an outlier's doubt counts for less."""
    fps = FeatureConfig().fps
    x = np.array([segment_descriptor(f, fps) for f in features])
    x = (x - x.mean(axis=0)) / (x.std(axis=0) + 1e-9)
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=-1)
    similarity = np.exp(-d2 / np.median(d2[np.triu_indices(len(x), 1)]))
    np.fill_diagonal(similarity, 0.0)
    density = similarity.sum(axis=1) / max(len(x) - 1, 1)
    return density / density.max()


def without_sentences(segment: PairsSegment) -> PairsSegment:
    """The same segment (clip, bounds, label) with no sentences yet."""
    return PairsSegment(segment.clip, segment.start_s, segment.end_s, label=segment.label)


def train_and_score(
    train: list[PairsSegment],
    test: list[PairsSegment],
    train_features: list[np.ndarray],
    test_features: list[np.ndarray],
    seed: int,
    kept: list[trained_model.TrainedModel] | None = None,
    config: DescriberConfig = CONFIG,
) -> tuple[float, float]:
    """(label acc, acc@1) on ``test`` of ``config`` trained on ``train``; the model goes to
    ``kept`` when given."""
    segments = train + test
    result = evaluating.evaluate_split(
        segments,
        train_features + test_features,
        list(range(len(train))),
        list(range(len(train), len(segments))),
        [config],
        k=5,
        seed=seed,
        on_model=None if kept is None else (lambda _, model: kept.append(model)),
    )[0]
    return float(result.report.label_accuracy or 0.0), float(result.report.accuracy_at_k[0])


def doubt(description: Description, measure: str) -> float:
    """The clip's uncertainty: ``top`` (the service's, 1 - P(top sentence)) or ``margin``
    (1 - the lead of the top sentence's probability over the second's); ``held-out`` and
    ``committee`` start from ``top`` (`collect` goes on from there)."""
    if measure in ("top", "held-out", "committee") or len(description.sentences) < 2:
        return description.uncertainty
    return 1.0 - (description.sentences[0][1] - description.sentences[1][1])


def crowd_mismatch(describer, features: np.ndarray, said: list[str]) -> float:  # type: ignore[no-untyped-def]
    """1 - the mean probability the model gives the clip's own sentences (1 with none)."""
    if not said:
        return 1.0
    _, posterior = describer.symbol_posterior(features)
    return 1.0 - float(np.mean([describer.probability(text, posterior) for text in said]))


def experts_disagree(describer, features: np.ndarray) -> float:  # type: ignore[no-untyped-def]
    """Query by committee: the share of the two recognition experts (the HMM bank, the
    descriptor model) whose best symbol is not the fused posterior's."""
    log_likelihoods = describer.symbol_log_likelihoods(features)
    top = int(np.argmax(describer._posterior(log_likelihoods, features)))
    votes = [int(np.argmax(log_likelihoods))]
    if describer.descriptor_model is not None:
        descriptor = segment_descriptor(features, describer.fps)
        votes.append(int(np.argmax(describer.descriptor_model.score(descriptor))))
    return float(np.mean([vote != top for vote in votes]))


def sentences_to_reach(curve: list[tuple[int, float, float]], level: float) -> int | None:
    for n, label_acc, _ in curve:
        if label_acc >= level - 1e-9:
            return n
    return None


def data_sets(data: Path, only: list[str] | None, tmp: Path):  # type: ignore[no-untyped-def]
    bandai = data / "bandai-1"
    if not only or "crowd" in only:
        segments = read_pairs(data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
        pool = [s for s in segments if s.split != "test"]
        test = [s for s in segments if s.split == "test"]
        yield "crowd-kit (real crowd), published split", pool, test, bandai
    if only and "crowd-folds" in only:
        # The same crowd with each group of styles held out in turn: 140 test clips in all
        # instead of 30, so one clip moves a fold's label acc by 0.03, not the whole run's.
        segments = read_pairs(data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
        for (train, held), styles in zip(folds_by_style(segments), STYLE_FOLDS, strict=True):
            name = f"crowd-kit (real crowd), styles {', '.join(styles)} held out"
            yield name, [segments[i] for i in train], [segments[i] for i in held], bandai
    if not only or "simulated" in only:
        pairs = tmp / "simulated.csv"
        with contextlib.redirect_stdout(io.StringIO()):
            build_pairs_bandai.main([str(bandai), "-o", str(pairs)])
        segments = read_pairs(pairs, split_column="split")
        held_out = set(STYLE_FOLDS[0])
        pool = [s for s in segments if style_of(s.clip) not in held_out]
        test = [s for s in segments if style_of(s.clip) in held_out]
        yield f"simulated Bandai-1, styles {', '.join(STYLE_FOLDS[0])} held out", pool, test, bandai


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--batch", type=int, default=31, help="sentences between retrains")
    parser.add_argument("--floor", type=int, default=2, help="the uncertain strategy's floor")
    parser.add_argument(
        "--measure",
        choices=["top", "margin", "held-out", "committee", "crowd", "crowd-top"],
        default="top",
        help="held-out: collected clips' doubt from the calibration folds (trains them: slower); "
        "committee: the mean of 1 - P(top) and the share of experts disagreeing with the top",
    )
    parser.add_argument(
        "--discount",
        choices=["since", "need"],
        default="since",
        help="uncertain: divide by 1 + sentences since scored (the service's), or times need",
    )
    parser.add_argument(
        "--density",
        type=float,
        default=0.0,
        help="uncertain: weigh each clip's doubt by its motion's typicality to this power",
    )
    parser.add_argument(
        "--calibrated",
        action="store_true",
        help="the service's model as it is, calibration folds included (about 5 times slower)",
    )
    parser.add_argument("--strategies", nargs="+", choices=STRATEGIES, default=list(STRATEGIES))
    parser.add_argument(
        "--only",
        choices=["crowd", "simulated", "crowd-folds"],
        action="append",
        help="crowd-folds (only when named): the real crowd's four style folds, each a pool "
        "and a test set, then their mean",
    )
    parser.add_argument("--json", type=Path, help="write the curves here")
    parser.add_argument("--svg", type=Path, help="draw the label-acc curves here")
    parser.add_argument("--from-json", type=Path, help="no run: report and draw these curves")
    args = parser.parse_args()
    if args.from_json:
        saved = json.loads(args.from_json.read_text())
        for name, curves in saved.items():
            print(f"\n## {name}")
            report(curves, int(curves["least-annotated"][0][-1][0]))
        if len(saved) > 1:
            summary(saved)
        if args.svg:
            args.svg.write_text(chart(saved))
        return 0
    out: dict[str, dict[str, list[list[tuple[int, float, float]]]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, pool, test, clips in data_sets(args.data, args.only, Path(tmp)):
            pool_features = load_segment_features(pool, clips, FeatureConfig())
            test_features = load_segment_features(test, clips, FeatureConfig())
            total = sum(len(s.sentences) for s in pool)
            print(f"\n## {name}: {len(pool)} pool clips, {total} sentences, {len(test)} test")
            curves: dict[str, list[list[tuple[int, float, float]]]] = {}
            for strategy in args.strategies:
                started = time.perf_counter()
                curves[strategy] = [
                    collect(
                        pool,
                        test,
                        pool_features,
                        test_features,
                        strategy,
                        seed,
                        args.batch,
                        args.floor,
                        args.measure,
                        args.discount,
                        args.density,
                        args.calibrated,
                    )
                    for seed in range(args.seeds)
                ]
                print(f"{strategy}: {time.perf_counter() - started:.0f} s", flush=True)
            out[name] = curves
            if "least-annotated" in curves:  # the reference of the table
                report(curves, total)
    if len(out) > 1:
        summary(out)
    if args.json:
        args.json.write_text(json.dumps(out))
    if args.svg:
        args.svg.write_text(chart(out))
    return 0


COLOURS = {"least-annotated": "#1f6fb4", "random": "#888888", "uncertain": "#c8302c"}


def chart(data: dict[str, dict[str, list[list[tuple[int, float, float]]]]]) -> str:
    """An SVG: per data set, label acc (mean over seeds, band +- one sd) against sentences."""
    width, height, margin = 460, 300, 48
    panels = []
    for p, (name, curves) in enumerate(data.items()):
        ox = p * (width + 20)
        xs = [n for n, _, _ in curves["least-annotated"][0]]
        x_max = max(xs)
        every = [v for runs in curves.values() for run in runs for _, v, _ in run]
        y_lo, y_hi = np.floor(min(every) * 10) / 10, min(1.0, np.ceil(max(every) * 10) / 10)

        def x_of(n: float, ox: int = ox, x_max: float = x_max) -> float:
            return ox + margin + (width - 1.5 * margin) * n / x_max

        def y_of(v: float, y_lo: float = y_lo, y_hi: float = y_hi) -> float:
            return height - margin + (2 * margin - height) * (v - y_lo) / max(y_hi - y_lo, 1e-9)

        parts = [f'<text x="{ox + margin}" y="18" font-size="13">{name}</text>']
        for tick in np.linspace(y_lo, y_hi, 5):
            y = y_of(float(tick))
            parts.append(
                f'<line x1="{x_of(0):.1f}" y1="{y:.1f}" x2="{x_of(x_max):.1f}" y2="{y:.1f}" '
                'stroke="#ddd"/>'
                f'<text x="{ox + margin - 6}" y="{y + 4:.1f}" font-size="11" '
                f'text-anchor="end">{tick:.2f}</text>'
            )
        step = max(1, len(xs) // 5)
        ticks = xs[::step]
        if xs[-1] - ticks[-1] > 0.5 * (xs[step] - xs[0] if len(xs) > step else 1):
            ticks.append(xs[-1])
        for n in ticks:
            parts.append(
                f'<text x="{x_of(n):.1f}" y="{height - margin + 16}" font-size="11" '
                f'text-anchor="middle">{n}</text>'
            )
        parts.append(
            f'<text x="{x_of(x_max / 2):.1f}" y="{height - 8}" font-size="12" '
            'text-anchor="middle">sentences collected</text>'
        )
        for strategy, runs in curves.items():
            values = np.array([[v for _, v, _ in run] for run in runs])
            mean, sd = values.mean(axis=0), values.std(axis=0)
            rows = list(zip(xs, mean, sd, strict=True))
            upper = [f"{x_of(n):.1f},{y_of(float(m + d)):.1f}" for n, m, d in rows]
            lower = [f"{x_of(n):.1f},{y_of(float(m - d)):.1f}" for n, m, d in rows]
            colour = COLOURS.get(strategy, "#000")
            parts.append(
                f'<polygon points="{" ".join(upper + lower[::-1])}" fill="{colour}" '
                'fill-opacity="0.12" stroke="none"/>'
            )
            line = " ".join(f"{x_of(n):.1f},{y_of(float(m)):.1f}" for n, m, _ in rows)
            parts.append(
                f'<polyline points="{line}" fill="none" stroke="{colour}" stroke-width="2"/>'
            )
        for k, strategy in enumerate(curves):
            y = height - margin - 12 - 16 * k
            parts.append(
                f'<line x1="{x_of(x_max) - 120:.1f}" y1="{y}" x2="{x_of(x_max) - 100:.1f}" '
                f'y2="{y}" stroke="{COLOURS.get(strategy, "#000")}" stroke-width="2"/>'
                f'<text x="{x_of(x_max) - 95:.1f}" y="{y + 4}" font-size="11">{strategy}</text>'
            )
        panels.append("".join(parts))
    total_width = len(data) * (width + 20)
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{total_width}" height="{height}" '
        f'viewBox="0 0 {total_width} {height}" font-family="sans-serif">'
        '<rect width="100%" height="100%" fill="white"/>'
        + "".join(panels)
        + '<text x="14" y="150" font-size="12" transform="rotate(-90 14 150)" '
        'text-anchor="middle">label acc</text></svg>\n'
    )


def report(curves: dict[str, list[list[tuple[int, float, float]]]], total: int) -> None:
    """The table: per strategy, label acc at a few budgets (mean +- sd over seeds), the area
    under the curve, and the sentences needed to reach least-annotated's final label acc."""
    points = [n for n, _, _ in curves["least-annotated"][0]]
    shown = sorted({points[len(points) * q // 4] for q in range(4)} | {points[-1]})
    final = float(np.mean([c[-1][1] for c in curves["least-annotated"]]))
    print(
        "| strategy | "
        + " | ".join(f"label acc at {n} ({n / total:.0%})" for n in shown)
        + " | area (mean label acc) | acc@1 area | sentences to reach least-annotated's final "
        f"{final:.2f} |"
    )
    print("|---" * (len(shown) + 4) + "|")
    for strategy, runs in curves.items():
        labels = np.array([[p[1] for p in run] for run in runs])
        acc1 = np.array([[p[2] for p in run] for run in runs])
        cells = []
        for n in shown:
            j = points.index(n)
            cells.append(f"{labels[:, j].mean():.2f} +- {labels[:, j].std():.2f}")
        reach = [sentences_to_reach(run, final) for run in runs]
        reached = [r for r in reach if r is not None]
        share = np.mean(reached) / total if reached else 0.0
        reach_text = (
            f"{np.mean(reached):.0f} ({share:.0%}; {len(reached)}/{len(runs)} runs)"
            if reached
            else "never"
        )
        print(
            f"| {strategy} | "
            + " | ".join(cells)
            + f" | {labels.mean():.3f} +- {labels.mean(axis=1).std():.3f}"
            + f" | {acc1.mean():.3f} | {reach_text} |",
            flush=True,
        )


def summary(data: dict[str, dict[str, list[list[tuple[int, float, float]]]]]) -> None:
    """One row per strategy over every data set: its area and its share of sentences to reach
    least-annotated's final label acc, each data set's in turn, and on how many it has the
    highest area."""
    names = list(data)
    strategies = [s for s in data[names[0]] if all(s in data[n] for n in names)]
    areas = {
        s: [float(np.mean([[p[1] for p in run] for run in data[n][s]])) for n in names]
        for s in strategies
    }
    print("\n## Every data set above")
    print("| strategy | areas | mean area | sentences to reach least-annotated's final | "
          "highest area on |")  # fmt: skip
    print("|---|---|---|---|---|")
    for s in strategies:
        shares = []
        for n in names:
            runs = data[n][s]
            total = int(runs[0][-1][0])
            final = float(np.mean([c[-1][1] for c in data[n].get("least-annotated", runs)]))
            reached = [r for r in (sentences_to_reach(run, final) for run in runs) if r]
            shares.append(f"{np.mean(reached) / total:.0%}" if reached else "never")
        best = sum(areas[s][j] >= max(areas[t][j] for t in strategies) for j in range(len(names)))
        print(
            f"| {s} | {', '.join(f'{a:.3f}' for a in areas[s])} | {np.mean(areas[s]):.3f} | "
            f"{', '.join(shares)} | {best} of {len(names)} |",
            flush=True,
        )


if __name__ == "__main__":
    raise SystemExit(main())
