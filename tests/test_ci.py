"""CI runs exactly README's test command, and that command checks lint, format and types."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_ci_runs_readme_test_command_with_the_code_checks():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)\n```", readme, re.S)
    test_command = blocks[1].strip()  # the second of the two opening commands
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert test_command in ci
    for check in ("ruff check .", "ruff format --check .", "mypy", "python -m pytest"):
        assert check in test_command, check
