"""serve, worker and migrate: the service's processes (the socket, the web processes, the
embedded worker and the signals that stop them) and the schema they need."""

from __future__ import annotations

import argparse
import logging
import socket

from app.cli.options import AddCommand, apply_data_dir, data_dir_option
from app.errors import AppError, InvalidInput
from app.http_stack import AUTO, EVENT_LOOPS, HTTP_PARSERS, http_stack

log = logging.getLogger(__name__)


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
    from app.users.service import CHEAP_HASHES_ENV, cheap_hashes

    apply_data_dir(args)
    settings = get_settings()
    if args.host not in LOOPBACK_HOSTS:
        # Anyone who can reach the port could forge a session signed with a known secret.
        problem = secret_problem(settings.secret_key)
        if problem:
            raise InvalidInput(f"refusing to listen on {args.host}: {problem}; {MAKE_SECRET_HINT}")
        if cheap_hashes():
            raise InvalidInput(
                f"refusing to listen on {args.host}: {CHEAP_HASHES_ENV}=1 hashes passwords "
                "too cheaply for anyone else to reach (it is for the test suite): unset it"
            )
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

    apply_data_dir(args)
    metrics.use_multiprocess_dir(get_settings().data_dir / "metrics")
    from worker.main import main as worker_main

    return worker_main()


def cmd_migrate(args: argparse.Namespace) -> int:
    from app.config import get_settings
    from app.db import make_engine
    from app.migrate import current_revisions, head_revisions, upgrade

    apply_data_dir(args)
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


def add_commands(command: AddCommand) -> None:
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
