"""train, describe and evaluate: the learner on files, without a database, and what each
prints (a summary line, ranked sentences or JSON lines, a table of scores)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from app.cli.options import AddCommand, quiet
from app.errors import AppError, InvalidInput

if TYPE_CHECKING:
    from app.learning.describer import Description


def _feature_config(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from app.motion.features import FeatureConfig

    joint_map = None
    if getattr(args, "joint_map", None):
        try:
            joint_map = json.loads(Path(args.joint_map).read_text())
        except (OSError, ValueError) as e:
            raise InvalidInput(f"--joint-map {args.joint_map}: {e}") from None
        if not isinstance(joint_map, dict):
            raise InvalidInput("--joint-map must hold a JSON object {key joint: rig joint name}")
    return FeatureConfig(joint_map=joint_map)


def cmd_train(args: argparse.Namespace) -> int:
    from app.training import trained_model

    config = trained_model.config_by_name(args.config)
    model = trained_model.train(
        clips_dir=args.clips,
        pairs_path=args.annotations,
        out=args.out,
        config=config,
        feature_config=_feature_config(args),
        random_state=args.seed,
        n_jobs=args.jobs,
        scheduler_address=args.scheduler,
        progress=not quiet(args),
        drafts=args.drafts,
    )
    describer = model.describer
    print(
        f"trained {args.config}: {model.meta['n_segments']} segments, "
        f"{model.meta['n_sentences']} sentences, {describer.n_symbols} motion symbols, "
        f"{len(describer.vocabulary)} words in {model.meta['trained_seconds']:.1f} s -> {args.out}"
    )
    return 0


def _sentences_json(description: Description) -> list[dict[str, object]]:
    return [{"text": t, "probability": round(p, 4)} for t, p in description.sentences]


def cmd_describe(args: argparse.Namespace) -> int:
    from app.training import describing, trained_model
    from app.training.dataset import clip_features

    model = trained_model.load_trained_model(args.model)
    failed = 0
    for clip in args.clips:
        try:
            features = clip_features(clip, model.features)
            if args.timeline:
                entries = describing.timeline_features(
                    model, features, start_s=args.start, end_s=args.end, k=args.k,
                    subject=args.subject,
                )  # fmt: skip
            else:
                description = describing.describe_features(
                    model, features, start_s=args.start, end_s=args.end, k=args.k,
                    subject=args.subject,
                )  # fmt: skip
        except AppError as e:
            if len(args.clips) == 1:
                raise
            failed += 1  # one bad clip among many: say so, describe the rest
            if args.json:
                print(json.dumps({"clip": str(clip), "error": str(e)}), flush=True)
            else:
                print(f"{clip}: error: {e}", file=sys.stderr)
            continue
        if args.json:
            out: dict[str, object] = {"clip": str(clip)}
            if args.timeline:
                out["timeline"] = [
                    {
                        "start_s": round(entry.start_s, 3),
                        "end_s": round(entry.end_s, 3),
                        "sentences": _sentences_json(entry.description),
                        "not_sure": entry.description.not_sure,
                    }
                    for entry in entries
                ]
            else:
                out["sentences"] = _sentences_json(description)
                out["not_sure"] = description.not_sure
                out["symbols"] = [
                    {"id": i, "log_likelihood": round(ll, 3), "probability": round(w, 4)}
                    for (i, ll), w in zip(description.symbols, description.weights, strict=True)
                ]
            print(json.dumps(out), flush=True)
            continue
        if len(args.clips) > 1:
            print(f"== {clip}")
        if args.timeline:
            for entry in entries:
                text, probability = entry.description.sentences[0]
                unsure = "  (not sure)" if entry.description.not_sure else ""
                span = f"{entry.start_s:7.2f} - {entry.end_s:7.2f} s"
                print(f"{span}  {text}   ({probability:.0%}){unsure}")
            continue
        for rank, (text, probability) in enumerate(description.sentences, start=1):
            print(f"{rank}. {text}   ({probability:.0%})")
        if description.not_sure:
            print("not sure: the model cannot tell these motions apart well")
    return 1 if failed else 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from app.training import evaluating, trained_model

    configs = [trained_model.config_by_name(name.strip()) for name in args.config.split(",")]
    results = evaluating.evaluate(
        clips_dir=args.clips,
        pairs_path=args.annotations,
        configs=configs,
        feature_config=_feature_config(args),
        test_fraction=None if args.split_column else args.test_fraction,
        split_column=args.split_column,
        k=args.k,
        seed=args.seed,
        n_jobs=args.jobs,
        scheduler_address=args.scheduler,
        progress=not quiet(args),
        drafts=args.drafts,
    )
    if args.json:
        print(json.dumps([r.as_dict() for r in results], indent=2))
        return 0
    header = ["config", "test segs", "symbols"]
    header += [f"acc@{i}" for i in range(1, args.k + 1)]
    header += ["BLEU-4", "ROUGE-L", "symbol acc", "label acc", f"distinct@{args.k}", "ECE"]
    header += [f"ECE@{args.k}", f"Brier@{args.k}", "not sure: wrong", "not sure: right"]
    header += ["ceiling"]
    print(" | ".join(header))

    def cell(value: float | None) -> str:
        return "-" if value is None else f"{value:.3f}"

    for r in results:
        report = r.report
        row = [r.config, str(report.n_segments), str(r.n_symbols) if r.n_symbols else "-"]
        row += [f"{a:.3f}" for a in report.accuracy_at_k]
        row += [f"{report.bleu4:.3f}", f"{report.rouge_l:.3f}", cell(report.symbol_accuracy)]
        row += [cell(report.label_accuracy), cell(report.distinct_at_k)]
        row += [cell(report.calibration_error), cell(report.calibration_error_top_k)]
        row += [cell(report.brier_top_k), cell(report.not_sure_wrong), cell(report.not_sure_right)]
        row += [f"{r.ceiling:.3f}"]
        print(" | ".join(row))
    return 0


def _learner_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--clips", required=True, type=Path, help="folder the clip paths start from")
    p.add_argument("--annotations", required=True, type=Path, help="pairs.csv (see README)")
    p.add_argument("--joint-map", help="JSON file {key joint: rig joint name} for unusual rigs")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--jobs", type=int, default=1, help="parallel HMM fits (joblib); -1 = all cores")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786")
    p.add_argument(
        "--drafts",
        choices=("exclude", "once", "include"),  # dataset.DRAFT_POLICIES, without numpy
        default="exclude",
        help="what accepted model drafts (provenance draft-accepted) count for: exclude "
        "(default), once (one copy per segment and model), include (every copy)",
    )


def add_commands(command: AddCommand) -> None:
    p = command("train", "train a model file from clips and sentences")
    _learner_options(p)
    p.add_argument("--out", required=True, type=Path, help="model file to write (.msm)")
    p.add_argument("--config", default="default", help="paper | default (default: default)")
    p.set_defaults(func=cmd_train)

    p = command("describe", "describe BVH clips with a trained model")
    p.add_argument("model", type=Path, help="a model file (.msm) from train or the web service")
    p.add_argument("clips", type=Path, nargs="+", metavar="clip", help="the BVH files to describe")
    p.add_argument("--start", type=float, help="segment start (s)")
    p.add_argument("--end", type=float, help="segment end (s)")
    p.add_argument("-k", type=int, default=5, help="number of sentences (default 5)")
    p.add_argument("--subject", help="the sentences' subject, e.g. 'she' (default: the crowd's)")
    p.add_argument(
        "--timeline",
        action="store_true",
        help="split each clip into motion primitives and describe each",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object per clip and line")
    p.set_defaults(func=cmd_describe)

    p = command("evaluate", "train on part of the data, score sentences on the rest")
    _learner_options(p)
    split = p.add_mutually_exclusive_group()
    split.add_argument(
        "--test-fraction", type=float, default=0.2, help="random share of clips (default 0.2)"
    )
    split.add_argument("--split-column", help="column whose value 'test' marks test segments")
    p.add_argument("-k", type=int, default=5, help="sentences scored per segment (default 5)")
    p.add_argument("--config", default="paper,default", help="comma-separated: paper,default")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_evaluate)
