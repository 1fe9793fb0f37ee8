"""The ``motionscribe`` command: train, describe and evaluate from the shell, and a demo.

Exit status: 0 done; 1 failed (an error the user can act on, ``AppError``, printed as one line
on stderr); 2 usage (a wrong option or argument, from argparse); 130 interrupted (Ctrl-C).

The commands are assembled here, in the order ``--help`` lists them; each module of ``app.cli``
adds its own (``add_commands``) and imports what its commands need only when one runs, so the
command starts light.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from app import __version__
from app.cli import data, learning, processes, users
from app.cli.options import common_options, log_level
from app.errors import AppError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def build_parser() -> argparse.ArgumentParser:
    """Every command, in the order --help lists them; each module adds its own."""
    common = common_options()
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

    learning.add_commands(command)
    data.add_commands(command)
    processes.add_commands(command)
    users.add_commands(command, common)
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
