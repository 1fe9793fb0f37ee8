"""Refresh the dependency locks in requirements/ from pyproject.toml.

    .venv/bin/python scripts/refresh_lock.py            # re-resolve, keep pins that still fit
    .venv/bin/python scripts/refresh_lock.py --upgrade  # the newest releases the ranges allow

pyproject.toml keeps version ranges for people who install the wheel; the service, the tests and
CI install exactly the pins written here, with every file's hash (pip's --require-hashes), so a
check that passed today passes on the next fresh machine too.

- requirements/test.txt: the app, the `test` extra and what builds the package (pyproject's
  build-system.requires, so `pip install --no-build-isolation -e .` fetches nothing unlocked).
- requirements/service.txt: the app and its build requirements only, constrained by test.txt so
  a package has one version in both files.

The resolution is uv's `pip compile --universal` for the lowest Python that `requires-python`
admits: one file for every platform pip may run on (a wheel hash for each), with markers where a
newer Python needs a newer release. The uv that runs is the one test.txt pins (`.venv/bin/uv`).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
REQUIREMENTS = ROOT / "requirements"
COMPILE_COMMAND = "python scripts/refresh_lock.py"


def find_uv() -> str:
    beside_python = Path(sys.executable).parent / "uv"
    if beside_python.is_file():
        return str(beside_python)
    found = shutil.which("uv")
    if found is None:
        sys.exit(
            "refresh_lock: uv not found; install the test lock first "
            "(.venv/bin/pip install --require-hashes -r requirements/test.txt)"
        )
    return found


def lowest_python(requires_python: str) -> str:
    match = re.search(r">=\s*(\d+\.\d+)", requires_python)
    if match is None:
        sys.exit(f"refresh_lock: requires-python {requires_python!r} names no lower bound")
    return match.group(1)


def compile_lock(
    uv: str,
    output: Path,
    *,
    pyproject: dict[str, Any],
    extras: list[str],
    constraint: Path | None,
    upgrade: bool,
) -> None:
    command = [uv, "pip", "compile", "pyproject.toml", "-", "--output-file", str(output)]
    command += ["--generate-hashes", "--universal", "--quiet"]
    command += ["--python-version", lowest_python(pyproject["project"]["requires-python"])]
    command += ["--custom-compile-command", COMPILE_COMMAND]
    for extra in extras:
        command += ["--extra", extra]
    if constraint is not None:
        command += ["--constraint", str(constraint)]
    if upgrade:
        command.append("--upgrade")
    # The build requirements come on stdin ("-"), so no extra input file has to be kept in step.
    stdin = "".join(f"{requirement}\n" for requirement in pyproject["build-system"]["requires"])
    subprocess.run(command, input=stdin, text=True, check=True, cwd=ROOT)
    print(f"wrote {output.relative_to(ROOT)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--upgrade", action="store_true", help="newest releases in range")
    args = parser.parse_args()
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    uv = find_uv()
    REQUIREMENTS.mkdir(exist_ok=True)
    test_lock = REQUIREMENTS / "test.txt"
    compile_lock(
        uv, test_lock, pyproject=pyproject, extras=["test"], constraint=None, upgrade=args.upgrade
    )
    # Relative, so the "# via -c requirements/test.txt" lines read the same on every machine.
    compile_lock(
        uv,
        REQUIREMENTS / "service.txt",
        pyproject=pyproject,
        extras=[],
        constraint=test_lock.relative_to(ROOT),
        upgrade=args.upgrade,
    )


if __name__ == "__main__":
    main()
