"""The ``motionscribe`` command: train, describe and evaluate from the shell, and a demo.

Exit status: 0 done; 1 failed (an error the user can act on, ``AppError``, printed as one line
on stderr); 2 usage (a wrong option or argument, from argparse); 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import json
import logging
import socket
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from app import __version__
from app.errors import AppError, InvalidInput
from app.http_stack import AUTO, EVENT_LOOPS, HTTP_PARSERS, http_stack

if TYPE_CHECKING:
    from app.learning.describer import Description

log = logging.getLogger(__name__)

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
# Commands that run until stopped log at INFO by default; the others print their own results
# and log only warnings unless -v.
SERVICE_COMMANDS = frozenset({"serve", "worker"})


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
    from app.training import pipeline

    config = pipeline.config_by_name(args.config)
    model = pipeline.train(
        clips_dir=args.clips,
        pairs_path=args.annotations,
        out=args.out,
        config=config,
        feature_config=_feature_config(args),
        random_state=args.seed,
        n_jobs=args.jobs,
        scheduler_address=args.scheduler,
        progress=not _quiet(args),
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
    from app.training import pipeline
    from app.training.dataset import clip_features

    model = pipeline.load_trained_model(args.model)
    failed = 0
    for clip in args.clips:
        try:
            features = clip_features(clip, model.features)
            if args.timeline:
                entries = pipeline.timeline_features(
                    model, features, start_s=args.start, end_s=args.end, k=args.k,
                    subject=args.subject,
                )  # fmt: skip
            else:
                description = pipeline.describe_features(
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
    from app.training import pipeline

    configs = [pipeline.config_by_name(name.strip()) for name in args.config.split(",")]
    results = pipeline.evaluate(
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
        progress=not _quiet(args),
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


def cmd_export(args: argparse.Namespace) -> int:
    """The admin's dataset export as a folder that train and evaluate read as it is."""
    from app.annotation.pairs import parse_selection
    from app.config import get_settings
    from app.db import make_engine, make_session_factory
    from app.export import service as export_service

    selection = parse_selection(
        status=args.status, annotator=args.annotator, since=args.since, until=args.until
    )
    _apply_data_dir(args)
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
    _apply_data_dir(args)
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
    bar = tqdm(desc="sentences", unit="sentence", disable=_quiet(args), leave=False)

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
    from app.training import pipeline

    out = Path(args.dir)
    pairs = demo_data.write_demo_dataset(
        out, n_clips_per_action=args.clips_per_action, seed=args.seed
    )
    print(f"generated demo clips and sentences in {out} ({pairs})")
    model_path = out / "demo.msm"
    pipeline.train(
        clips_dir=out / "clips",
        pairs_path=pairs,
        out=model_path,
        config=pipeline.config_by_name("default"),
        progress=not _quiet(args),
    )
    model = pipeline.load_trained_model(model_path)
    for action, clip in demo_data.write_demo_queries(out, seed=args.seed + 1).items():
        description = pipeline.describe_clip(model, clip, k=3)
        said = "; ".join(text for text, _ in description.sentences)
        print(f"new {action} clip {clip.name}: {said}")
    print(f"\nmodel: {model_path}\ntry: motionscribe describe {model_path} {clip}")
    return 0


def _apply_data_dir(args: argparse.Namespace) -> None:
    """--data-dir wins over the environment; settings are read after this."""
    import os

    from pydantic import ValidationError

    from app.config import get_settings

    if getattr(args, "data_dir", None):
        os.environ["MOTIONSCRIBE_DATA_DIR"] = str(Path(args.data_dir).resolve())
    get_settings.cache_clear()
    try:
        get_settings()
    except ValidationError as e:
        # A bad environment is the operator's to fix: say which setting, not a traceback.
        problems = "; ".join(str(err["msg"]).removeprefix("Value error, ") for err in e.errors())
        raise InvalidInput(f"configuration: {problems}") from None


def _exit_on_signal(signum: int, _frame: object) -> None:
    raise SystemExit(0)


def positive_int(value: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        number = int(value)
    except ValueError:
        number = 0
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1 (got {value!r})")
    return number


def _listen(host: str, port: int) -> tuple[socket.socket, str]:
    """A bound, listening socket and its URL; bound here (not by uvicorn) so the start line
    names the real port (``--port 0`` picks a free one) and a taken port fails before the
    worker starts."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # IPPROTO_TCP, not 0: asyncio turns Nagle off (TCP_NODELAY) only on sockets that say so, and
    # with Nagle on, a keep-alive client waits ~40 ms (delayed ACK) for every response after
    # its first.
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
        sock.listen(2048)
    except OSError as e:
        sock.close()
        raise InvalidInput(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    bound_port = sock.getsockname()[1]
    shown = f"[{host}]" if family == socket.AF_INET6 else host
    return sock, f"http://{shown}:{bound_port}"


# Addresses that mean "every interface": no client sends one as its Host.
WILDCARD_ADDRESSES = frozenset({"0.0.0.0", "::", ""})


def cmd_serve(args: argparse.Namespace) -> int:
    import os
    import signal

    import uvicorn

    from app import metrics
    from app.config import LOOPBACK_HOSTS, MAKE_SECRET_HINT, get_settings, secret_problem
    from app.logs import LOG_FORMAT_ENV, LOG_LEVEL_ENV
    from app.migrate import upgrade

    _apply_data_dir(args)
    settings = get_settings()
    if args.host not in LOOPBACK_HOSTS:
        # Anyone who can reach the port could forge a session signed with a known secret.
        problem = secret_problem(settings.secret_key)
        if problem:
            raise InvalidInput(f"refusing to listen on {args.host}: {problem}; {MAKE_SECRET_HINT}")
        if not settings.allowed_hosts and args.host in WILDCARD_ADDRESSES:
            log.warning(
                "listening on every address, but only the loopback names are allowed as Host: "
                "set MOTIONSCRIBE_ALLOWED_HOSTS to the names clients reach this server by"
            )
        elif not settings.allowed_hosts:
            # The web processes read the environment: the host bound is a name clients use.
            os.environ["MOTIONSCRIBE_ALLOWED_HOSTS"] = ",".join(
                [*sorted(LOOPBACK_HOSTS), args.host]
            )
            get_settings.cache_clear()
            settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    # Before anything records a metric; the worker started below inherits the directory.
    metrics.use_multiprocess_dir(settings.data_dir / "metrics")
    upgrade(settings.resolved_database_url)  # before the worker starts claiming jobs
    sock, url = _listen(args.host, args.port)
    supervisor = None
    if not args.no_worker:
        from worker.supervisor import WorkerSupervisor

        # The web processes read the worker's state from here for /healthz.
        status_path = (settings.data_dir / "run" / f"worker-{os.getpid()}.json").resolve()
        os.environ["MOTIONSCRIBE_WORKER_STATUS_FILE"] = str(status_path)
        get_settings.cache_clear()
        env = os.environ.copy()
        env[LOG_LEVEL_ENV] = logging.getLevelName(logging.getLogger().level)
        env[LOG_FORMAT_ENV] = args.log_format
        supervisor = WorkerSupervisor(
            status_path=status_path, env=env, backoff_base_s=settings.worker_restart_backoff_s
        )
        supervisor.start()
        from app import readiness

        readiness.watch_embedded_worker(
            lambda: None if supervisor.state == "ok" else f"the worker is {supervisor.state}"
        )
    # uvicorn re-raises the SIGTERM that stopped it once it has shut down; with the default
    # action that kills this process before `finally`, orphaning the worker. Exit instead.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    many = args.workers > 1
    if many:
        # The web processes are spawned: they get this environment and nothing else, so they
        # log as told here (and read the worker's state from its status file, set above).
        os.environ[LOG_LEVEL_ENV] = logging.getLevelName(logging.getLogger().level)
        os.environ[LOG_FORMAT_ENV] = args.log_format
    stack = http_stack(args.http, args.loop)
    config = uvicorn.Config(
        "app.main:create_web_process_app" if many else "app.main:create_app",
        factory=True,
        http=stack.http,
        loop=stack.loop,
        workers=args.workers,
        host=args.host,
        port=sock.getsockname()[1],
        log_config=None,  # our handler and format (app.logs); our access line (app.middleware)
        access_log=False,
        proxy_headers=True,
        forwarded_allow_ips=args.forwarded_allow_ips,
        root_path=args.root_path,
        server_header=False,
    )
    log.info(
        "listening on %s (%s, data %s%s%s)",
        url,
        stack,
        settings.data_dir,
        f", {args.workers} web processes" if many else "",
        ", no worker"
        if supervisor is None or supervisor.process is None
        else f", worker pid {supervisor.process.pid}",
    )
    try:
        if many:
            from uvicorn.supervisors import Multiprocess

            # Restarts a web process that dies; SIGTERM/SIGINT stop them all, then us.
            Multiprocess(config, sockets=[sock]).run()
        else:
            uvicorn.Server(config).run(sockets=[sock])
    finally:
        if supervisor is not None:
            supervisor.stop()
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    from app import metrics
    from app.config import get_settings

    _apply_data_dir(args)
    metrics.use_multiprocess_dir(get_settings().data_dir / "metrics")
    from worker.main import main as worker_main

    return worker_main()


def cmd_migrate(args: argparse.Namespace) -> int:
    from app.config import get_settings
    from app.db import make_engine
    from app.migrate import current_revisions, head_revisions, upgrade

    _apply_data_dir(args)
    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    url = settings.resolved_database_url
    engine = make_engine(url)
    try:
        with engine.connect() as connection:
            before = current_revisions(connection)
        heads = head_revisions()
        if args.check:
            at = ", ".join(sorted(before)) or "no revision (never migrated)"
            if before != heads:
                raise AppError(
                    f"the database is at {at}; head is {', '.join(sorted(heads))}: "
                    "run motionscribe migrate"
                )
            print(f"the database is at head ({at})")
            return 0
        upgrade(url)
        with engine.connect() as connection:
            after = current_revisions(connection)
    finally:
        engine.dispose()
    was = ", ".join(sorted(before)) or "empty"
    now = ", ".join(sorted(after))
    print(f"database migrated from {was} to {now}" if before != after else f"already at {now}")
    return 0


def cmd_users_create(args: argparse.Namespace) -> int:
    import getpass

    from app.config import get_settings
    from app.db import make_engine, make_session_factory
    from app.migrate import upgrade
    from app.users import service as user_service

    _apply_data_dir(args)
    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.resolved_database_url)
    password = args.password
    if args.ask_password:
        password = getpass.getpass(f"password for {args.name}: ")
    engine = make_engine(settings.resolved_database_url)
    with make_session_factory(engine)() as session:
        existing = user_service.get_by_name(session=session, name=args.name)
        if args.if_missing and existing is not None:
            # README's first command runs this on every start: a second run is not a failure.
            print(f"{existing.role} {existing.name} exists already: left as it is")
            engine.dispose()
            return 0
        user = user_service.create(
            session=session, name=args.name, role=args.role, password=password
        )
        print(f"created {user.role} {user.name} (id {user.id})")
        if args.token:
            # The token alone on the last line, so scripts can take it with `tail -n 1`.
            print(user_service.issue_token(session=session, user=user, name="cli"))
    engine.dispose()
    return 0


def cmd_users_token(args: argparse.Namespace) -> int:
    from app.config import get_settings
    from app.db import make_engine, make_session_factory
    from app.errors import NotFound
    from app.migrate import upgrade
    from app.users import service as user_service

    _apply_data_dir(args)
    settings = get_settings()
    upgrade(settings.resolved_database_url)
    engine = make_engine(settings.resolved_database_url)
    with make_session_factory(engine)() as session:
        user = user_service.get_by_name(session=session, name=args.name)
        if user is None:
            raise NotFound(f"no user {args.name!r}")
        print(user_service.issue_token(session=session, user=user, name=args.label))
    engine.dispose()
    return 0


def _common_options() -> argparse.ArgumentParser:
    """-v, -q and --log-format, accepted before or after the subcommand.

    Defaults are SUPPRESS so a subcommand's parser does not overwrite what was given before it.
    """
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=argparse.SUPPRESS,
        help="log more: DEBUG for serve and worker, INFO for the other commands",
    )
    common.add_argument(
        "-q",
        "--quiet",
        action="count",
        default=argparse.SUPPRESS,
        help="log less (warnings only for serve and worker, errors otherwise); no progress bars",
    )
    common.add_argument(
        "--log-format",
        choices=["text", "json"],
        default=argparse.SUPPRESS,
        help="text lines for people (default) or one JSON object a line for log shippers",
    )
    return common


def _quiet(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "quiet", 0))


def log_level(args: argparse.Namespace) -> int:
    """INFO for serve and worker, WARNING otherwise; each -v one step more, -q one step less."""
    base = logging.INFO if args.command in SERVICE_COMMANDS else logging.WARNING
    steps = getattr(args, "verbose", 0) - getattr(args, "quiet", 0)
    return min(logging.CRITICAL, max(logging.DEBUG, base - 10 * steps))


def build_parser() -> argparse.ArgumentParser:
    common = _common_options()
    parser = argparse.ArgumentParser(
        prog="motionscribe",
        description=__doc__.splitlines()[0],
        epilog="Exit status: 0 done, 1 failed (the message says why), 2 wrong usage, "
        "130 interrupted.",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"motionscribe {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help_text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help_text, description=help_text, parents=[common])

    def data_dir_option(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--data-dir",
            help="database (SQLite), media and model files live here "
            "(default: $MOTIONSCRIBE_DATA_DIR, else ./motionscribe-data)",
        )

    def learner_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--clips", required=True, type=Path, help="folder the clip paths start from")
        p.add_argument("--annotations", required=True, type=Path, help="pairs.csv (see README)")
        p.add_argument("--joint-map", help="JSON file {key joint: rig joint name} for unusual rigs")
        p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
        p.add_argument(
            "--jobs", type=int, default=1, help="parallel HMM fits (joblib); -1 = all cores"
        )
        p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786")
        p.add_argument(
            "--drafts",
            choices=("exclude", "once", "include"),  # dataset.DRAFT_POLICIES, without numpy
            default="exclude",
            help="what accepted model drafts (provenance draft-accepted) count for: exclude "
            "(default), once (one copy per segment and model), include (every copy)",
        )

    p = command("train", "train a model file from clips and sentences")
    learner_options(p)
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
    learner_options(p)
    split = p.add_mutually_exclusive_group()
    split.add_argument(
        "--test-fraction", type=float, default=0.2, help="random share of clips (default 0.2)"
    )
    split.add_argument("--split-column", help="column whose value 'test' marks test segments")
    p.add_argument("-k", type=int, default=5, help="sentences scored per segment (default 5)")
    p.add_argument("--config", default="paper,default", help="comma-separated: paper,default")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_evaluate)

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

    p = command("serve", "run the web service (and a worker) on the embedded default")
    data_dir_option(p)
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; others need MOTIONSCRIBE_SECRET_KEY)",
    )
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000; 0 = any free)")
    p.add_argument("--no-worker", action="store_true", help="do not start a worker alongside")
    p.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        metavar="N",
        help="web processes on the one port (default 1); there is still one background worker, "
        "and rate limits and sessions are shared through the database (or Redis)",
    )
    p.add_argument(
        "--forwarded-allow-ips",
        default="127.0.0.1",
        metavar="IPS",
        help="comma-separated proxy addresses (or '*') whose X-Forwarded-For/-Proto are "
        "trusted for the client address and https (default 127.0.0.1)",
    )
    p.add_argument(
        "--root-path",
        default="",
        metavar="PATH",
        help="the path prefix a reverse proxy serves the site under, e.g. /motionscribe",
    )
    p.add_argument(
        "--http",
        choices=sorted(HTTP_PARSERS),
        default=AUTO,
        help="uvicorn's HTTP parser (default auto: httptools when installed, else h11)",
    )
    p.add_argument(
        "--loop",
        choices=sorted(EVENT_LOOPS),
        default=AUTO,
        help="uvicorn's event loop (default auto: uvloop when installed, else asyncio)",
    )
    p.set_defaults(func=cmd_serve)

    p = command("migrate", "bring the database schema to this version (serve does it too)")
    data_dir_option(p)
    p.add_argument(
        "--check", action="store_true", help="only say whether it is at head (exit 1 if not)"
    )
    p.set_defaults(func=cmd_migrate)

    p = command("worker", "run a background worker (render and train jobs)")
    data_dir_option(p)
    p.set_defaults(func=cmd_worker)

    users = command("users", "manage users and API tokens").add_subparsers(
        dest="users_command", required=True, metavar="ACTION"
    )
    p = users.add_parser("create", help="create a user", parents=[common])
    p.add_argument("name", help="sign-in name")
    p.add_argument(
        "--role", required=True, choices=["annotator", "researcher", "admin"], help="what they do"
    )
    data_dir_option(p)
    p.add_argument("--password", help="sign-in password (or --ask-password)")
    p.add_argument("--ask-password", action="store_true", help="read the password from the tty")
    p.add_argument("--token", action="store_true", help="also issue an API token (last line)")
    p.add_argument(
        "--if-missing",
        action="store_true",
        help="a user of that name already there is left as it is (exit 0), not an error",
    )
    p.set_defaults(func=cmd_users_create)
    p = users.add_parser("token", help="issue a new API token for a user", parents=[common])
    p.add_argument("name", help="the user's sign-in name")
    data_dir_option(p)
    p.add_argument("--label", default="cli", help="a name for the token (default cli)")
    p.set_defaults(func=cmd_users_token)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from app.logs import configure_logging

    parser = build_parser()
    args = parser.parse_args(argv)
    args.log_format = getattr(args, "log_format", "text")
    configure_logging(log_level(args), args.log_format)
    try:
        return int(args.func(args))
    except AppError as e:
        print(f"motionscribe {args.command}: error: {e}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    raise SystemExit(main())
