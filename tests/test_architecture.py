"""The import rules of docs/architecture.md, read from the source (ast, nothing is imported).

Every ``import`` and ``from ... import`` under app/ and worker/ counts: at module level, inside
functions and under ``if TYPE_CHECKING:``. The rules:

- no cycle between modules;
- no cycle between domains (``app.<package>``, a top-level module of app/ is its own domain;
  ``worker`` is one);
- app.api and app.web are the edges: nothing else imports them (app.main, which mounts them, may),
  and neither imports the other;
- the pure core (app.motion, app.learning) imports no web, database or service library and no
  app module outside the core;
- the job queue is an interface: outside app.jobs, only app.jobs.queue is imported (app.models,
  which gathers every table for Alembic, may import app.jobs.models), and no SQL string outside
  app/jobs names the ``jobs`` table.

Each rule is also run on a made-up offender, so a rule that cannot fail is noticed.
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "worker")
EDGES = ("app.api", "app.web")
EDGE_MOUNT = frozenset({"app.main"})  # builds the application from both edges
CORE = ("app.motion", "app.learning")
JOBS = "app.jobs"
JOBS_INTERFACE = frozenset({"app.jobs", "app.jobs.queue"})  # what the rest may import of app.jobs
TABLE_REGISTRY = "app.models"  # imports every domain's tables for Alembic and the tests
# SQL that reads or writes a table named jobs: "FROM jobs", "UPDATE jobs", "INTO jobs", ...
JOBS_TABLE_SQL = re.compile(r"\b(from|join|into|update|table|truncate)\s+\"?jobs\b", re.IGNORECASE)
NOT_IN_CORE = frozenset(
    {
        "sqlalchemy",
        "fastapi",
        "starlette",
        "pydantic",
        "jinja2",
        "uvicorn",
        "httpx",
        "redis",
        "psycopg",
        "psycopg2",
        "prometheus_client",
        "alembic",
    }
)


@dataclass(frozen=True)
class Import:
    importer: str
    target: str  # a module of the project, or an outside one as written
    line: int


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported_names(module: str, is_package: bool, node: ast.AST) -> list[list[str]]:
    """The dotted names an import statement loads, each as its candidates, best first (for
    ``from m import x``: ``m.x`` if that is a module, else ``m``, which defines x)."""
    if isinstance(node, ast.Import):
        return [[alias.name] for alias in node.names]
    if isinstance(node, ast.ImportFrom):
        if node.level:
            base = module.split(".") if is_package else module.split(".")[:-1]
            base = base[: len(base) - (node.level - 1)]
            source = ".".join([*base, *([node.module] if node.module else [])])
        else:
            source = node.module or ""
        return [[f"{source}.{alias.name}", source] for alias in node.names]
    return []


def read_imports(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, list[Import]]:
    """{module: its imports} for every module of ``packages`` under ``root``.

    A name inside the project resolves to the module that defines it (``app.db.utcnow`` ->
    ``app.db``); a name outside keeps its top-level package (``sqlalchemy``).
    """
    paths = {
        _module_name(root, path): path
        for package in packages
        for path in sorted((root / package).rglob("*.py"))
    }

    def resolve(candidates: list[str]) -> str:
        for name in candidates:
            if name in paths:
                return name
        head = candidates[-1]
        while head and head not in paths:
            head = head.rpartition(".")[0]
        return head or candidates[-1].split(".")[0]

    graph: dict[str, list[Import]] = {}
    for module, path in paths.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        found: dict[str, Import] = {}
        for node in ast.walk(tree):
            for candidates in _imported_names(module, path.name == "__init__.py", node):
                target = resolve(candidates)
                if target != module and target not in found:
                    found[target] = Import(module, target, getattr(node, "lineno", 0))
        graph[module] = sorted(found.values(), key=lambda i: (i.line, i.target))
    return graph


def loads(graph: Mapping[str, list[Import]], module: str) -> set[str]:
    """The project modules importing ``module`` runs: each import's target and the packages
    above it (importing ``app.clips.models`` runs ``app/clips/__init__.py`` first)."""
    out = set()
    for i in graph[module]:
        if i.target in graph:
            parts = i.target.split(".")
            out |= {".".join(parts[:n]) for n in range(1, len(parts) + 1)} & set(graph)
    out.discard(module)
    return out


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def cycles(edges: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:  # recursion depth is the longest import chain: small
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in edges.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return sorted(found)


def _witnesses(graph: Mapping[str, list[Import]], group: Iterable[str], key=lambda m: m) -> str:
    members = set(group)
    lines = [
        f"  {i.importer} -> {i.target} (line {i.line})"
        for module in sorted(graph)
        if key(module) in members
        for i in graph[module]
        if i.target in graph and key(i.target) in members and key(i.target) != key(module)
    ]
    return "\n".join(lines)


def module_cycles(graph: Mapping[str, list[Import]]) -> list[str]:
    edges = {m: sorted(loads(graph, m)) for m in graph}
    return [
        f"modules import each other round: {', '.join(c)}\n{_witnesses(graph, c)}"
        for c in cycles(edges)
    ]


def domain_of(module: str) -> str:
    """``app.<package>`` (a top-level module of app/ is its own), ``worker``, ``app``."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "app" else parts[0]


def domain_cycles(graph: Mapping[str, list[Import]]) -> list[str]:
    edges: dict[str, set[str]] = defaultdict(set)
    for module, imports in graph.items():
        for i in imports:
            if i.target in graph and domain_of(i.target) != domain_of(module):
                edges[domain_of(module)].add(domain_of(i.target))
    return [
        f"domains import each other round: {', '.join(c)}\n{_witnesses(graph, c, domain_of)}"
        for c in cycles(edges)
    ]


def edge_imports(graph: Mapping[str, list[Import]]) -> list[str]:
    """Imports of app.api or app.web from outside that edge (app.main excepted)."""
    problems = []
    for module, imports in sorted(graph.items()):
        if module in EDGE_MOUNT:
            continue
        for i in imports:
            for edge in EDGES:
                if _within(i.target, edge) and not _within(module, edge):
                    problems.append(
                        f"{module} imports {i.target} (line {i.line}): {edge} is an edge"
                    )
    return problems


def core_imports(graph: Mapping[str, list[Import]]) -> list[str]:
    """Imports from the pure core of outside libraries it must not use, or of app modules
    outside the core."""
    problems = []
    for module, imports in sorted(graph.items()):
        if not any(_within(module, core) for core in CORE):
            continue
        for i in imports:
            if i.target in NOT_IN_CORE:
                problems.append(f"{module} imports {i.target} (line {i.line}): the core is pure")
            elif (
                i.target in graph
                and i.target not in PACKAGES  # the package itself (``from app import x``)
                and not any(_within(i.target, core) for core in CORE)
            ):
                problems.append(
                    f"{module} imports {i.target} (line {i.line}): the core imports only itself"
                )
    return problems


def job_queue_imports(graph: Mapping[str, list[Import]]) -> list[str]:
    """Imports of app.jobs' backends or table from outside app.jobs: everyone else goes through
    app.jobs.queue, so that a new backend is one module of app/jobs."""
    problems = []
    for module, imports in sorted(graph.items()):
        if _within(module, JOBS):
            continue
        for i in imports:
            if not _within(i.target, JOBS) or i.target in JOBS_INTERFACE:
                continue
            if module == TABLE_REGISTRY and i.target == f"{JOBS}.models":
                continue
            problems.append(
                f"{module} imports {i.target} (line {i.line}): use app.jobs.queue, the job queue's"
                " interface"
            )
    return problems


def jobs_table_named(root: Path, packages: Iterable[str] = PACKAGES) -> list[str]:
    """String constants outside app/jobs that name the jobs table: SQL text (``FROM jobs``), or
    a ``table("jobs", ...)`` / ``Table("jobs", ...)`` construct."""
    problems = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            module = _module_name(root, path)
            if _within(module, JOBS):
                continue
            lines = set()
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
                if isinstance(node, ast.Constant) and isinstance(node.value, str):
                    if JOBS_TABLE_SQL.search(node.value):
                        lines.add(node.lineno)
                elif isinstance(node, ast.Call) and node.args:
                    func = node.func
                    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
                    first = node.args[0]
                    if name.lower() == "table" and getattr(first, "value", None) == "jobs":
                        lines.add(node.lineno)
            problems += [
                f"{module} names the jobs table (line {line}): use app.jobs.queue"
                for line in sorted(lines)
            ]
    return problems


RULES = {
    "module cycles": module_cycles,
    "domain cycles": domain_cycles,
    "edge imports": edge_imports,
    "core imports": core_imports,
    "job queue imports": job_queue_imports,
}


@pytest.fixture(scope="module")
def project() -> dict[str, list[Import]]:
    return read_imports(ROOT)


@pytest.mark.parametrize("rule", sorted(RULES))
def test_the_project_keeps_the_rule(project, rule):
    problems = RULES[rule](project)
    assert not problems, "\n".join(problems)


def test_nothing_outside_app_jobs_names_the_jobs_table():
    problems = jobs_table_named(ROOT)
    assert not problems, "\n".join(problems)


def test_the_reader_sees_every_module_and_every_kind_of_import(project):
    assert {"app.main", "app.annotation.tasks", "app.motion.bvh", "worker.jobs"} <= set(project)
    targets = {i.target for i in project["app.training.runs"]}
    assert {"app.training.trained_model", "app.annotation.models", "sqlalchemy"} <= targets
    # Inside a function (the worker loads the learner only when training) ...
    assert "app.training.runs" in {i.target for i in project["worker.jobs"]}
    # ... and for the type checker only.
    assert "app.learning.ngram" in {i.target for i in project["app.annotation.task_scoring"]}


# --- each rule on a made-up offender -----------------------------------------------------------
def write_project(root: Path, modules: Mapping[str, str]) -> dict[str, list[Import]]:
    """Write ``{dotted module: source}`` as files (packages get an __init__.py) and read them."""
    for name, source in modules.items():
        parts = name.split(".")
        for i in range(1, len(parts)):
            package = root.joinpath(*parts[:i])
            package.mkdir(exist_ok=True)
            (package / "__init__.py").touch()
        root.joinpath(*parts[:-1], parts[-1] + ".py").write_text(source)
    (root / "worker").mkdir(exist_ok=True)
    (root / "worker" / "__init__.py").touch()
    return read_imports(root)


def test_a_cycle_through_a_function_level_import_is_found(tmp_path):
    graph = write_project(
        tmp_path,
        {
            "app.clips.service": "from app.clips import media\n",
            "app.clips.media": "def f():\n    from app.clips.service import g\n",
        },
    )
    (problem,) = module_cycles(graph)
    assert "app.clips.media, app.clips.service" in problem and "line 2" in problem


def test_a_cycle_through_a_type_checking_relative_import_is_found(tmp_path):
    graph = write_project(
        tmp_path,
        {
            "app.jobs.a": (
                "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import B\n"
            ),
            "app.jobs.b": "import app.jobs.a\n",
        },
    )
    assert len(module_cycles(graph)) == 1


def test_a_cycle_between_domains_is_found_though_no_module_cycles(tmp_path):
    graph = write_project(
        tmp_path,
        {
            "app.annotation.tasks": "from app.training.serving import TaskScorer\n",
            "app.training.serving": "from app.annotation.models import Annotation\n",
            "app.annotation.models": "X = 1\n",
        },
    )
    assert module_cycles(graph) == []
    assert domain_of("worker.jobs") == "worker" and domain_of("app.cli") == "app.cli"
    (problem,) = domain_cycles(graph)
    assert "app.annotation, app.training" in problem
    assert "app.annotation.tasks -> app.training.serving" in problem


def test_an_import_of_an_edge_from_a_service_is_found(tmp_path):
    graph = write_project(
        tmp_path,
        {
            "app.api.deps": "X = 1\n",
            "app.web.context": "from app.api.deps import X\n",
            "app.clips.service": "def f():\n    from app.web import context\n",
            "app.main": "from app.api import deps\nfrom app.web import context\n",
        },
    )
    problems = edge_imports(graph)
    assert len(problems) == 2, problems
    assert problems[0].startswith("app.clips.service imports app.web")
    assert problems[1].startswith("app.web.context imports app.api")


def test_a_core_module_importing_a_database_library_or_a_service_is_found(tmp_path):
    graph = write_project(
        tmp_path,
        {
            "app.errors": "class AppError(Exception): ...\n",
            "app.motion.bvh": "import numpy as np\nfrom sqlalchemy.orm import Session\n",
            "app.learning.text": "from app.motion import bvh\nfrom app.errors import AppError\n",
        },
    )
    problems = core_imports(graph)
    assert problems == [
        "app.learning.text imports app.errors (line 2): the core imports only itself",
        "app.motion.bvh imports sqlalchemy (line 2): the core is pure",
    ]


def test_an_import_of_the_job_table_or_a_backend_outside_app_jobs_is_found(tmp_path):
    graph = write_project(
        tmp_path,
        {
            "app.jobs.models": "class Job: ...\n",
            "app.jobs.database": "from app.jobs.models import Job\n",
            "app.jobs.queue": "from app.jobs import database\n",
            "app.models": "import app.jobs.models\n",
            "app.clips.service": "from app.jobs import queue as job_queue\n",
            "app.stats.service": "def f():\n    from app.jobs.models import Job\n",
            "worker.main": "from app.jobs.database import DatabaseQueue\n",
        },
    )
    assert job_queue_imports(graph) == [
        "app.stats.service imports app.jobs.models (line 2): use app.jobs.queue, the job queue's"
        " interface",
        "worker.main imports app.jobs.database (line 1): use app.jobs.queue, the job queue's"
        " interface",
    ]


def test_sql_naming_the_jobs_table_outside_app_jobs_is_found(tmp_path):
    write_project(
        tmp_path,
        {
            "app.jobs.database": 'Q = "SELECT id FROM jobs"\n',
            "app.stats.service": (
                "from sqlalchemy import table, text\n"
                'def f(s):\n    s.execute(text("select 1 from  jobs where kind = :k"))\n'
                'J = table("jobs")\n'
                'DOC = "the worker runs jobs from the queue"\n'
            ),
        },
    )
    assert jobs_table_named(tmp_path) == [
        "app.stats.service names the jobs table (line 3): use app.jobs.queue",
        "app.stats.service names the jobs table (line 4): use app.jobs.queue",
    ]
