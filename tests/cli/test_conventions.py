"""The motionscribe command's conventions: --version, help on every option, -v/-q anywhere,
exit status 0 done / 1 failed / 2 usage."""

from __future__ import annotations

import argparse
import logging
import subprocess
import sys

import pytest

from app import __version__
from app.cli.main import build_parser, main
from app.cli.options import log_level


def _parsers(parser: argparse.ArgumentParser, name: str = "motionscribe"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


def test_every_option_and_argument_has_help():
    missing = [
        f"{name}: {action.option_strings or action.dest}"
        for name, parser in _parsers(build_parser())
        for action in parser._actions
        if not isinstance(action, argparse._SubParsersAction)
        and not (action.help and action.help.strip())
    ]
    assert not missing, missing


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"motionscribe {__version__}"


@pytest.mark.parametrize(
    ("argv", "level"),
    [
        (["serve"], logging.INFO),
        (["worker"], logging.INFO),
        (["-v", "serve"], logging.DEBUG),
        (["serve", "-v"], logging.DEBUG),
        (["serve", "-q"], logging.WARNING),
        (["-q", "worker"], logging.WARNING),
        (["demo"], logging.WARNING),
        (["demo", "-v"], logging.INFO),
        (["-v", "users", "token", "x"], logging.INFO),
        (["users", "token", "x", "-v"], logging.INFO),
        (["users", "-q", "create", "x", "--role", "admin"], logging.ERROR),
        (["-vv", "describe", "m", "c"], logging.DEBUG),
    ],
)
def test_verbosity_options_work_anywhere(argv, level):
    assert log_level(build_parser().parse_args(argv)) == level


def test_log_format_anywhere():
    parser = build_parser()
    assert parser.parse_args(["--log-format", "json", "worker"]).log_format == "json"
    assert parser.parse_args(["worker", "--log-format", "json"]).log_format == "json"


def test_exit_status_usage_2_failure_1_success_0(tmp_path):
    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=120
        )

    usage = run("train", "--no-such-option")
    assert usage.returncode == 2 and "usage:" in usage.stderr
    failed = run("describe", str(tmp_path / "absent.msm"), str(tmp_path / "absent.bvh"))
    assert failed.returncode == 1, failed.stderr
    assert failed.stderr.startswith("motionscribe describe: error: ")
    assert len(failed.stderr.strip().splitlines()) == 1, failed.stderr  # no traceback
    assert run("--version").returncode == 0
    assert "Exit status: 0 done, 1 failed" in run("--help").stdout


def test_train_and_evaluate_offer_every_draft_policy_of_the_dataset():
    """The CLI lists the policies without importing the learner (it starts without numpy)."""
    from app.training.dataset import DRAFT_POLICIES

    parsers = dict(_parsers(build_parser()))
    for command in ("motionscribe train", "motionscribe evaluate"):
        (drafts,) = [a for a in parsers[command]._actions if "--drafts" in a.option_strings]
        assert tuple(drafts.choices) == DRAFT_POLICIES and drafts.default == "exclude"
