"""docker-compose.yml and the Dockerfile, checked without Docker (not on our machines).

The compose file must parse, name the three services with their images, commands, health
checks and volumes; every command must be one the ``motionscribe`` CLI accepts; the environment
must make valid production settings; and nothing the image needs may be left out by
.dockerignore.
"""

import fnmatch
import re
from pathlib import Path

import pytest
import yaml
from sqlalchemy.engine import make_url

from app.cli.main import build_parser
from app.config import Settings

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_declares_db_web_and_worker(compose):
    services = compose["services"]
    assert set(services) == {"db", "web", "worker"}
    db = services["db"]
    assert db["image"] == "postgres:16"
    # Over TCP, so the image's socket-only first-boot init server does not count as ready.
    (probe,) = [part for part in db["healthcheck"]["test"] if "pg_isready" in part]
    assert probe.split()[:3] == ["pg_isready", "-h", "127.0.0.1"], probe
    assert any(v.endswith(":/var/lib/postgresql/data") for v in db["volumes"])
    for name in ("web", "worker"):
        assert services[name]["build"] == "."
        assert services[name]["depends_on"]["db"] == {"condition": "service_healthy"}
    # The worker starts after web has applied the migrations.
    assert services["worker"]["depends_on"]["web"] == {"condition": "service_healthy"}
    assert "/readyz" in " ".join(services["web"]["healthcheck"]["test"])
    assert set(compose["volumes"]) >= {"pgdata", "media"}
    # A worker that crashes (or loses its database) comes back by itself.
    assert services["worker"]["restart"] in {"unless-stopped", "always", "on-failure"}


def test_compose_healthcheck_commands_run_and_name_real_routes(compose):
    """Each health check is valid Python (or pg_isready) and asks for a route the app serves."""
    from app.main import create_app

    settings = Settings(data_dir=Path("/nonexistent"), database_url="sqlite://")
    routes = {getattr(r, "path", None) for r in create_app(settings, migrate=False).routes}
    web = compose["services"]["web"]["healthcheck"]["test"]
    assert web[:3] == ["CMD", "python", "-c"], web
    compile(web[3], "healthcheck", "exec")
    for url in re.findall(r"https?://[^'\"]+", web[3]):
        path = "/" + url.split("/", 3)[3]
        assert path in routes, f"{path} is not a route of the app"


def test_compose_commands_are_valid_cli_invocations(compose):
    parser = build_parser()
    web = compose["services"]["web"]["command"]
    assert web[0] == "motionscribe"
    args = parser.parse_args(web[1:])
    assert (args.command, args.host, args.port, args.no_worker) == ("serve", "0.0.0.0", 8000, True)
    worker = compose["services"]["worker"]["command"]
    assert worker[0] == "motionscribe" and parser.parse_args(worker[1:]).command == "worker"
    assert compose["services"]["web"]["ports"][0].endswith(":8000")


def substitute(value, variables):
    """Compose's ${NAME}, ${NAME:-default} and ${NAME:?error} interpolation."""

    def replace(match):
        name, op, arg = match.group(1), match.group(2), match.group(3)
        if name in variables:
            return variables[name]
        if op == ":?":
            raise KeyError(f"{name}: {arg}")
        return arg or ""

    return re.sub(r"\$\{(\w+)(?:(:-|:\?)([^}]*))?\}", replace, value)


def test_compose_environment_makes_production_settings(compose, tmp_path):
    web, worker = compose["services"]["web"], compose["services"]["worker"]
    assert web["environment"] == worker["environment"]
    env = web["environment"]
    assert env["MOTIONSCRIBE_ENVIRONMENT"] == "production"
    # The secret comes from the host environment, and compose refuses to start without it.
    with pytest.raises(KeyError, match="MOTIONSCRIBE_SECRET_KEY"):
        substitute(env["MOTIONSCRIBE_SECRET_KEY"], {})
    resolved = {
        k: substitute(v, {"MOTIONSCRIBE_SECRET_KEY": "s3cret-for-the-test-" + "x" * 32})
        for k, v in env.items()
    }
    url = make_url(resolved["DATABASE_URL"])
    assert (url.drivername, url.host, url.port, url.database) == (
        "postgresql+psycopg",
        "db",
        5432,
        compose["services"]["db"]["environment"]["POSTGRES_DB"],
    )
    assert url.username == compose["services"]["db"]["environment"]["POSTGRES_USER"]
    settings = Settings(
        database_url=resolved["DATABASE_URL"],
        environment=resolved["MOTIONSCRIBE_ENVIRONMENT"],
        secret_key=resolved["MOTIONSCRIBE_SECRET_KEY"],
        data_dir=Path(resolved["MOTIONSCRIBE_DATA_DIR"]),
    )
    assert settings.resolved_database_url == resolved["DATABASE_URL"]
    # Web and worker share the data directory (clips, renders, model files) on one volume.
    data_dir = resolved["MOTIONSCRIBE_DATA_DIR"]
    for service in (web, worker):
        assert f"media:{data_dir}" in service["volumes"]


def test_dockerfile_installs_the_wheel_and_serves():
    text = (ROOT / "Dockerfile").read_text()
    stages = re.findall(r"^FROM (\S+)(?: AS (\w+))?$", text, re.M)
    assert stages == [("python:3.11-slim", "deps"), ("deps", "wheel"), ("deps", "")]
    # The image runs the built wheel from site-packages, not an editable checkout; the wheel is
    # built with the lock's setuptools, nothing fetched beside it.
    assert "pip install -e" not in text
    assert "pip wheel --no-deps --no-build-isolation --wheel-dir /dist ." in text
    assert re.search(r"pip install --no-deps /tmp/dist/motionscribe-\*\.whl", text)
    assert "pip check" in text
    for source in re.findall(r"^COPY (?!--from)(\S+) ", text, re.M):
        assert (ROOT / source).exists(), source
    cmd = re.search(r"^CMD (\[.*\])$", text, re.M)
    assert cmd is not None
    assert yaml.safe_load(cmd.group(1)) == [
        "motionscribe",
        "serve",
        "--host",
        "0.0.0.0",
        "--port",
        "8000",
        "--no-worker",
    ]
    # The image listens beyond loopback, so it runs as production: no weak or default secret.
    assert re.search(r"^\s+MOTIONSCRIBE_ENVIRONMENT=production", text, re.M)


def ignored(path, patterns):
    return any(fnmatch.fnmatch(path, p) or fnmatch.fnmatch(path.split("/")[0], p) for p in patterns)


def test_dockerignore_keeps_what_the_image_needs():
    patterns = [
        line.strip()
        for line in (ROOT / ".dockerignore").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    needed = ["pyproject.toml", "README.md", "alembic.ini", "app/main.py", "worker/main.py"]
    needed += ["requirements/service.txt"]
    needed += ["migrations/env.py", "templates/base.html", "static", "app/_resources/templates"]
    for path in needed:
        assert (ROOT / path).exists(), path
        assert not ignored(path, patterns), path
    for path in (".venv", ".git", "motionscribe.egg-info", ".env"):
        assert ignored(path, patterns), path


def test_compose_names_only_paths_and_volumes_that_exist(compose):
    declared = set(compose["volumes"])
    for name, service in compose["services"].items():
        if "build" in service:
            context = ROOT / service["build"]
            assert (context / "Dockerfile").is_file(), name
        for volume in service.get("volumes", []):
            source, target = volume.split(":")[:2]
            assert source in declared, f"{name}: volume {source} is not declared"
            assert target.startswith("/"), f"{name}: {target} is not an absolute path"
        for variable, value in (service.get("environment") or {}).items():
            if variable.endswith("_DIR"):
                mounted = [v.split(":")[1] for v in service.get("volumes", [])]
                assert value in mounted, f"{name}: {variable}={value} is not on a volume"


def test_docs_name_only_commands_and_options_the_cli_has():
    """Every `motionscribe ...` line in README and docs/operations.md parses."""
    parser = build_parser()
    checked = 0
    for doc in ("README.md", "docs/operations.md"):
        for line in (ROOT / doc).read_text().splitlines():
            line = line.strip()
            line = re.sub(r"\s+#\s.*$", "", line)  # a shell comment after the command
            command = re.sub(r"^(\S*/)?motionscribe\s+", "", line)
            if command == line or line.startswith(("#", "|", "`")):
                continue
            words = [w for w in command.split() if w not in ("\\",)]
            words = re.sub(r"\[[^\]]*\]", "", " ".join(words)).split()
            if not words or words[0] not in parser._subparsers._group_actions[0].choices:
                continue
            try:
                parser.parse_args(words)
            except SystemExit as e:
                raise AssertionError(f"{doc}: motionscribe {' '.join(words)}") from e
            checked += 1
    assert checked >= 5, checked  # the code-block lines of both documents
