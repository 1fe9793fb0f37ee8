"""The test tree's layout: tests/ mirrors app/, and test modules share helpers only via tests/utils.

A test module (``test_*.py`` or ``conftest.py``) that imports another test module couples the two:
renaming or moving one breaks the other, and pytest may import the helper's tests twice. Builders
belong in tests/utils/ instead; fixtures reach tests through conftest.py, never through imports.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.utils import REPO_ROOT

TESTS = REPO_ROOT / "tests"

# app/ domains with services -> the tests/ folder testing them. The job queue (app/jobs) is
# claimed, leased and retried by the worker, so its tests live with the worker's.
DOMAINS = {
    "annotation": "annotation",
    "clips": "clips",
    "users": "users",
    "stats": "stats",
    "export": "export",
    "interchange": "interchange",
    "training": "training",
    "jobs": "worker",
}


def is_test_module(path: Path) -> bool:
    return path.name == "conftest.py" or (path.name.startswith("test_") and path.suffix == ".py")


def _allowed(module: str) -> bool:
    """Anything outside tests/ is fine; inside it, only the tests.utils package."""
    return not (module == "tests" or module.startswith("tests.")) or (
        module == "tests.utils" or module.startswith("tests.utils.")
    )


def forbidden_imports(source: str, filename: str = "<source>") -> list[str]:
    """The test-module imports in ``source`` (module-level or inside functions), as written.

    Relative imports count as test-module imports too: every file under tests/ is in a package.
    """
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names if not _allowed(alias.name)]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                found.append("." * node.level + (node.module or ""))
            elif node.module == "tests":
                # "from tests import utils" is the helpers; "from tests import conftest" is not
                found += [f"tests.{a.name}" for a in node.names if a.name != "utils"]
            elif node.module is not None and not _allowed(node.module):
                found.append(node.module)
    return found


def test_no_test_module_imports_another_test_module():
    offenders = {
        str(path.relative_to(REPO_ROOT)): bad
        for path in sorted(TESTS.rglob("*.py"))
        if is_test_module(path) and (bad := forbidden_imports(path.read_text(), str(path)))
    }
    assert offenders == {}, (
        f"test modules import other test modules (move helpers to tests/utils/): {offenders}"
    )


@pytest.mark.parametrize(
    "source",
    [
        "from tests.web.conftest import sign_in",
        "from tests.conftest import REPO_ROOT",
        "import tests.annotation.test_annotations",
        "from tests import conftest",
        "from .test_annotate import add_clips",
        "def helper():\n    from tests.motion.test_boundaries import walk_then_squat\n",
    ],
)
def test_forbidden_imports_catches_a_test_module_import(source):
    assert forbidden_imports(source) != []


@pytest.mark.parametrize(
    "source",
    [
        "from tests.utils import make_user",
        "from tests.utils.browser import sign_in",
        "import tests.utils.clips",
        "from tests import utils",
        "from app.clips import service",
        "import testsuite",
    ],
)
def test_forbidden_imports_lets_helpers_and_the_app_through(source):
    assert forbidden_imports(source) == []


def test_utils_import_no_test_module_either():
    """Helpers importing a test module would bring the coupling back by the side door."""
    offenders = {
        str(path.relative_to(REPO_ROOT)): bad
        for path in sorted((TESTS / "utils").rglob("*.py"))
        if (bad := forbidden_imports(path.read_text(), str(path)))
    }
    assert offenders == {}


@pytest.mark.parametrize(("domain", "folder"), DOMAINS.items())
def test_each_app_domain_has_its_tests_folder(domain, folder):
    assert (REPO_ROOT / "app" / domain / "__init__.py").is_file(), f"app/{domain}: update DOMAINS"
    tests = TESTS / folder
    assert (tests / "__init__.py").is_file(), f"tests/{folder}/ missing (or not a package)"
    assert any(tests.glob("test_*.py")), f"tests/{folder}/ holds no tests"


def test_every_test_folder_is_a_package():
    """Same basenames (tests/clips/test_boundaries.py, tests/motion/...) need package names."""
    folders = {p.parent for p in TESTS.rglob("test_*.py")}
    missing = sorted(
        str(f.relative_to(REPO_ROOT)) for f in folders if not (f / "__init__.py").exists()
    )
    assert missing == []


def test_tests_api_is_gone():
    """Tests live by domain, not by the HTTP layer they happen to go through."""
    assert not (TESTS / "api").exists()
