"""export and import: the service's dataset out to a folder and annotations in from other
tools; and the demo, which makes a dataset of generated motion and learns from it."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.options import AddCommand, apply_data_dir, data_dir_option, quiet
from app.errors import InvalidInput


def cmd_export(args: argparse.Namespace) -> int:
    """The admin's dataset export as a folder that train and evaluate read as it is."""
    from app.annotation.pair_rows import parse_selection
    from app.config import get_settings
    from app.db import make_engine, make_session_factory
    from app.export import service as export_service

    selection = parse_selection(
        status=args.status, annotator=args.annotator, since=args.since, until=args.until
    )
    apply_data_dir(args)
    settings = get_settings()
    url = settings.resolved_database_url
    if not settings.database_url and not (settings.data_dir / "motionscribe.db").is_file():
        raise InvalidInput(f"no database in {settings.data_dir}: give the service's --data-dir")
    engine = make_engine(url)
    try:
        with make_session_factory(engine)() as session:
            n = export_service.dataset_dir(
                session=session,
                media_dir=settings.media_dir,
                out=args.out,
                selection=selection,
                include_unlinked=args.include_unlinked,
                part=args.part,
            )
    finally:
        engine.dispose()
    print(
        f"exported {n} (segment, sentence) pairs to {args.out}: train with\n"
        f"  motionscribe train --clips {args.out} --annotations {args.out / 'pairs.csv'} "
        "--out model.msm"
    )
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    """Import annotations from KIT, HumanML3D, ELAN or a pairs CSV (a dry run unless --commit)."""
    from app.config import get_settings
    from app.db import make_engine, make_session_factory
    from app.interchange import report
    from app.interchange import service as import_service
    from app.jobs import queue as job_queue

    data = report.read_path(args.path)
    apply_data_dir(args)
    settings = get_settings()
    if not settings.database_url and not (settings.data_dir / "motionscribe.db").is_file():
        raise InvalidInput(f"no database in {settings.data_dir}: give the service's --data-dir")
    from tqdm import tqdm

    url = settings.resolved_database_url
    engine = make_engine(url)
    # The clips it creates queue their renders: with the queue the worker waits on.
    sessions = job_queue.bind(
        make_session_factory(engine), job_queue.get_queue(settings.job_queue, url)
    )
    bar = tqdm(desc="sentences", unit="sentence", disable=quiet(args), leave=False)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        with sessions() as session:
            summary = import_service.import_annotations(
                session=session,
                media_dir=settings.media_dir,
                data=data,
                filename=args.path.name,
                options=import_service.ImportOptions(
                    format=args.format,
                    namespace=args.namespace or args.format,
                    subject_words=settings.subject_words,
                    max_chars=settings.sentence_max_chars,
                    min_words=settings.sentence_min_words,
                    keep_status=args.keep_status,
                    limits=settings.bvh_limits,
                    tiers=tuple(args.tiers.split(",")) if args.tiers else None,
                ),
                commit=args.commit,
                progress=progress,
            )
    finally:
        bar.close()
        engine.dispose()
    print("\n".join(report.summary_lines(summary)))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from app.demo import dataset as demo_data
    from app.training import describing, trained_model

    out = Path(args.dir)
    pairs = demo_data.write_demo_dataset(
        out, n_clips_per_action=args.clips_per_action, seed=args.seed
    )
    print(f"generated demo clips and sentences in {out} ({pairs})")
    model_path = out / "demo.msm"
    trained_model.train(
        clips_dir=out / "clips",
        pairs_path=pairs,
        out=model_path,
        config=trained_model.config_by_name("default"),
        progress=not quiet(args),
    )
    model = trained_model.load_trained_model(model_path)
    for action, clip in demo_data.write_demo_queries(out, seed=args.seed + 1).items():
        description = describing.describe_clip(model, clip, k=3)
        said = "; ".join(text for text, _ in description.sentences)
        print(f"new {action} clip {clip.name}: {said}")
    print(f"\nmodel: {model_path}\ntry: motionscribe describe {model_path} {clip}")
    return 0


def add_commands(command: AddCommand) -> None:
    p = command("export", "write the dataset export (pairs.csv and its clips) to a folder")
    data_dir_option(p)
    p.add_argument(
        "--out", required=True, type=Path, help="folder to create (must not exist, or be empty)"
    )
    p.add_argument(
        "--status",
        help="review statuses, comma-separated (pending, approved, rejected) or all; "
        "default: all but rejected",
    )
    p.add_argument(
        "--include-unlinked",
        action="store_true",
        help="also the sentences no segment links yet, as whole-clip rows",
    )
    p.add_argument("--annotator", help="only these annotators' sentences (names, commas)")
    p.add_argument("--since", help="written on or after this date (2026-12-01) or ISO time")
    p.add_argument("--until", help="written up to this date (that day included) or ISO time")
    p.add_argument(
        "--part",
        choices=["train", "val", "test"],
        help="only the clips of this part of the train/val/test split (by clip, 80/5/15)",
    )
    p.set_defaults(func=cmd_export)

    p = command(
        "import", "bring in annotations from KIT, HumanML3D, ELAN or a pairs CSV (dry run first)"
    )
    # choices: app.interchange.service.IMPORT_FORMATS (not imported here: the CLI starts light)
    data_dir_option(p)
    p.add_argument("path", type=Path, help="the file, zip or folder to import")
    p.add_argument(
        "--format",
        required=True,
        choices=["pairs", "humanml3d", "kit", "elan", "label-studio"],
        help="what the file is (docs/interchange.md)",
    )
    p.add_argument(
        "--tiers", help="ELAN: the tiers to read, comma-separated (default: all but segments)"
    )
    p.add_argument(
        "--namespace", help="annotator ids become '<namespace>:<id>' (default: the format)"
    )
    p.add_argument(
        "--keep-status",
        action="store_true",
        help="keep a pairs CSV's review status (default: every sentence starts pending)",
    )
    p.add_argument(
        "--commit",
        action="store_true",
        help="write it (all or nothing); without it, only say what would happen",
    )
    p.set_defaults(func=cmd_import)

    p = command("demo", "generate synthetic clips and sentences, train, describe")
    p.add_argument("--dir", default="demo", help="where to write the demo data (default ./demo)")
    p.add_argument(
        "--clips-per-action", type=int, default=6, help="synthetic clips per action (default 6)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(func=cmd_demo)
