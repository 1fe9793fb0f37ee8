"""What several commands share: -v, -q and --log-format (and the log level they set), and
--data-dir (which wins over the environment)."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from pathlib import Path

from app.errors import InvalidInput

# Commands that run until stopped log at INFO by default; the others print their own results
# and log only warnings unless -v.
SERVICE_COMMANDS = frozenset({"serve", "worker"})

# How a command module adds a command: (name, help) -> its parser, with the common options.
AddCommand = Callable[[str, str], argparse.ArgumentParser]


def common_options() -> argparse.ArgumentParser:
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


def quiet(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "quiet", 0))


def log_level(args: argparse.Namespace) -> int:
    """INFO for serve and worker, WARNING otherwise; each -v one step more, -q one step less."""
    base = logging.INFO if args.command in SERVICE_COMMANDS else logging.WARNING
    steps = getattr(args, "verbose", 0) - getattr(args, "quiet", 0)
    return min(logging.CRITICAL, max(logging.DEBUG, base - 10 * steps))


def data_dir_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data-dir",
        help="database (SQLite), media and model files live here "
        "(default: $MOTIONSCRIBE_DATA_DIR, else ./motionscribe-data)",
    )


def apply_data_dir(args: argparse.Namespace) -> None:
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
