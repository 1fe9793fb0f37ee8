"""requirements/*.txt, the hash-pinned locks, agree with pyproject.toml and are what is installed.

pyproject.toml keeps version ranges for the wheel; the README's commands, `.ci/run` and the
Dockerfile install the locks (scripts/refresh_lock.py writes them). These tests keep the two from
drifting: every pin inside its range, every dependency (and every dependency of one) pinned, no pin
that nothing needs, one version per package in both files, and this environment equal to the lock.
"""

from __future__ import annotations

import importlib.metadata
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest
from packaging.markers import Marker
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SERVICE_LOCK = ROOT / "requirements" / "service.txt"
TEST_LOCK = ROOT / "requirements" / "test.txt"


@dataclass(frozen=True)
class Pin:
    name: str  # canonical
    version: Version
    marker: Marker | None
    n_hashes: int

    def applies_here(self) -> bool:
        return self.marker is None or self.marker.evaluate()


def read_lock(text: str) -> list[Pin]:
    """The pins of a `pip compile --generate-hashes` file (continuation lines joined)."""
    pins = []
    joined = re.sub(r"\\\n", " ", text)
    for line in joined.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        hashes = re.findall(r"--hash=sha256:[0-9a-f]{64}", line)
        requirement = Requirement(re.sub(r"\s--hash=\S+", "", line).strip())
        (specifier,) = requirement.specifier  # exactly one ==
        assert specifier.operator == "==", line
        pins.append(
            Pin(
                canonicalize_name(requirement.name),
                Version(specifier.version),
                requirement.marker,
                len(hashes),
            )
        )
    return pins


def project_requirements(*, with_test: bool) -> list[Requirement]:
    names = list(PYPROJECT["project"]["dependencies"]) + list(PYPROJECT["build-system"]["requires"])
    if with_test:
        names += PYPROJECT["project"]["optional-dependencies"]["test"]
    return [Requirement(name) for name in names]


def out_of_range(requirements: list[Requirement], pins: list[Pin]) -> list[str]:
    """Each requirement that has no pin, or a pin (for any Python or platform) outside its range."""
    problems = []
    for requirement in requirements:
        name = canonicalize_name(requirement.name)
        versions = [pin.version for pin in pins if pin.name == name]
        if not versions:
            problems.append(f"{requirement}: not in the lock")
        for version in versions:
            if not requirement.specifier.contains(version, prereleases=True):
                problems.append(f"{requirement}: locked at {version}")
    return problems


def installed_closure(roots: list[Requirement]) -> dict[str, str]:
    """Canonical name -> installed version of every distribution the roots need here."""
    found: dict[str, str] = {}
    pending = [(root, frozenset(root.extras)) for root in roots]
    visited: set[tuple[str, frozenset[str]]] = set()
    while pending:
        requirement, extras = pending.pop()
        name = canonicalize_name(requirement.name)
        if (name, extras) in visited:
            continue
        visited.add((name, extras))
        distribution = importlib.metadata.distribution(requirement.name)
        found[name] = distribution.version
        for line in distribution.requires or []:
            needed = Requirement(line)
            if needed.marker is None or any(
                needed.marker.evaluate({"extra": extra}) for extra in extras | {""}
            ):
                pending.append((needed, frozenset(needed.extras)))
    return found


def test_read_lock_reads_pins_markers_and_hashes():
    text = (
        "# header\n"
        "numpy==2.4.6 ; python_full_version < '3.12' \\\n"
        "    --hash=sha256:" + "a" * 64 + " \\\n"
        "    --hash=sha256:" + "b" * 64 + "\n"
        "    # via motionscribe (pyproject.toml)\n"
        "Jinja2==3.1.6 \\\n"
        "    --hash=sha256:" + "c" * 64 + "\n"
    )
    numpy, jinja = read_lock(text)
    assert (numpy.name, str(numpy.version), numpy.n_hashes) == ("numpy", "2.4.6", 2)
    assert str(numpy.marker) == 'python_full_version < "3.12"'
    assert (jinja.name, jinja.n_hashes, jinja.marker) == ("jinja2", 1, None)


def test_out_of_range_names_a_pin_outside_its_range_and_a_missing_one():
    pins = read_lock("numpy==1.20.0 \\\n    --hash=sha256:" + "a" * 64 + "\n")
    problems = out_of_range([Requirement("numpy>=1.26"), Requirement("scipy>=1.11")], pins)
    assert problems == ["numpy>=1.26: locked at 1.20.0", "scipy>=1.11: not in the lock"]


@pytest.mark.parametrize("lock", [SERVICE_LOCK, TEST_LOCK], ids=["service", "test"])
def test_lock_pins_every_package_once_with_hashes(lock):
    pins = read_lock(lock.read_text())
    assert len(pins) > 50
    for pin in pins:
        assert pin.n_hashes >= 1, pin.name
    # One version per package and environment: a second pin must be for other markers.
    by_name: dict[str, list[Pin]] = {}
    for pin in pins:
        by_name.setdefault(pin.name, []).append(pin)
    for name, same in by_name.items():
        assert sum(pin.applies_here() for pin in same) <= 1, name


@pytest.mark.parametrize(
    ("lock", "with_test"), [(SERVICE_LOCK, False), (TEST_LOCK, True)], ids=["service", "test"]
)
def test_lock_satisfies_pyproject_ranges(lock, with_test):
    assert (
        out_of_range(project_requirements(with_test=with_test), read_lock(lock.read_text())) == []
    )


def test_service_lock_pins_the_test_lock_versions():
    """One version of a package in both files (markers may differ: the tests need more)."""
    test_versions: dict[str, set[Version]] = {}
    for pin in read_lock(TEST_LOCK.read_text()):
        test_versions.setdefault(pin.name, set()).add(pin.version)
    for pin in read_lock(SERVICE_LOCK.read_text()):
        assert pin.version in test_versions.get(pin.name, set()), (pin.name, str(pin.version))


@pytest.mark.parametrize(
    ("lock", "with_test"), [(SERVICE_LOCK, False), (TEST_LOCK, True)], ids=["service", "test"]
)
def test_lock_is_the_closure_of_pyproject_dependencies(lock, with_test):
    """Every package the dependencies need here is pinned, and nothing else is."""
    needed = installed_closure(project_requirements(with_test=with_test))
    locked = {
        pin.name: str(pin.version) for pin in read_lock(lock.read_text()) if pin.applies_here()
    }
    assert sorted(set(needed) - set(locked)) == [], "needed but not locked"
    assert sorted(set(locked) - set(needed)) == [], "locked but needed by nothing"


def test_installed_environment_is_the_test_lock():
    """What runs these tests is what the lock pins (README's test command installs it)."""
    wrong = []
    for pin in read_lock(TEST_LOCK.read_text()):
        if not pin.applies_here():
            continue
        try:
            installed = importlib.metadata.version(pin.name)
        except importlib.metadata.PackageNotFoundError:
            installed = "not installed"
        if installed != str(pin.version):
            wrong.append(f"{pin.name}: locked {pin.version}, installed {installed}")
    assert wrong == [], "reinstall: .venv/bin/pip install --require-hashes -r requirements/test.txt"


def test_install_commands_use_the_locks_with_hashes():
    readme = (ROOT / "README.md").read_text()
    service_command, test_command = re.findall(r"```bash\n(.*?)\n```", readme, re.S)[:2]
    assert "pip install --progress-bar on --require-hashes -r requirements/service.txt" in (
        service_command
    )
    assert "pip install --progress-bar on --require-hashes -r requirements/test.txt" in test_command
    for command in (service_command, test_command):
        # The package itself, with nothing resolved or built outside the lock.
        assert "pip install -q --no-deps --no-build-isolation -e ." in command
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "pip install --require-hashes -r /tmp/requirements.txt" in dockerfile
    assert "COPY requirements/service.txt /tmp/requirements.txt" in dockerfile
