"""No session can be forged with a public or guessable signing secret.

The built-in default secret is in the source, so any cookie signed with it can be forged. Serving
beyond loopback with it (or with a short secret) must be refused before the port opens.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from pydantic import ValidationError

from app.config import DEFAULT_SECRET, SECRET_MIN_CHARS, Settings
from app.users.service import CHEAP_HASHES_ENV
from tests.utils import free_port
from tests.utils.processes import wait_until_healthy

ROOT = Path(__file__).resolve().parents[2]
STRONG_SECRET = "k" * SECRET_MIN_CHARS


@pytest.fixture()
def clean_env():
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.pop("DATABASE_URL", None)
    env["PYTHONPATH"] = str(ROOT)
    return env


def _serve(data_dir: Path, host: str, port: int, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--data-dir", str(data_dir)]
        + ["--host", host, "--port", str(port), "--no-worker"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _refused_on_every_address(data_dir: Path, env: dict[str, str]) -> str:
    """What `serve` on 0.0.0.0 said as it refused, before it set anything up or opened a port."""
    port = free_port()
    server = _serve(data_dir, "0.0.0.0", port, env)
    try:
        output, _ = server.communicate(timeout=60)
    finally:
        server.kill()
    assert server.returncode not in (0, None), output
    assert "Traceback" not in output
    assert not (data_dir / "motionscribe.db").exists()
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1)
    return output


@pytest.mark.parametrize(
    ("secret", "environment"),
    [
        (None, None),  # no secret at all: the public default
        (DEFAULT_SECRET, None),
        ("short-secret", None),
        (None, "local"),
        ("", None),
    ],
    ids=["unset", "default", "short", "unset-local", "empty"],
)
def test_serve_refuses_public_host_without_strong_secret(tmp_path, clean_env, secret, environment):
    if secret is not None:
        clean_env["MOTIONSCRIBE_SECRET_KEY"] = secret
    if environment is not None:
        clean_env["MOTIONSCRIBE_ENVIRONMENT"] = environment
    output = _refused_on_every_address(tmp_path / "data", clean_env)
    assert "MOTIONSCRIBE_SECRET_KEY" in output
    assert "secrets.token_urlsafe" in output  # how to make one


def test_serve_refuses_public_host_with_the_test_suites_cheap_password_hashes(tmp_path, clean_env):
    clean_env["MOTIONSCRIBE_SECRET_KEY"] = STRONG_SECRET
    clean_env[CHEAP_HASHES_ENV] = "1"
    assert CHEAP_HASHES_ENV in _refused_on_every_address(tmp_path / "data", clean_env)


@pytest.mark.slow
@pytest.mark.parametrize("host", ["0.0.0.0", "127.0.0.2"])
def test_serve_public_host_with_strong_secret_starts(tmp_path, clean_env, host):
    """...and answers only the Host names allowed (DNS rebinding): without
    MOTIONSCRIBE_ALLOWED_HOSTS, the loopback names and the address it binds, if it names one."""
    clean_env["MOTIONSCRIBE_SECRET_KEY"] = STRONG_SECRET
    port = free_port()
    server = _serve(tmp_path / "data", host, port, clean_env)
    reach = "127.0.0.1" if host == "0.0.0.0" else host
    try:
        wait_until_healthy(server, f"http://{reach}:{port}")
        for name, status in [("evil.com", 400), ("localhost", 200), (reach, 200)]:
            answer = httpx.get(f"http://{reach}:{port}/healthz", headers={"Host": name})
            assert answer.status_code == status, (name, answer.text)
    finally:
        server.terminate()
        output, _ = server.communicate(timeout=30)
    assert ("MOTIONSCRIBE_ALLOWED_HOSTS" in output) == (host == "0.0.0.0"), output


@pytest.mark.parametrize("secret", ["", "x" * (SECRET_MIN_CHARS - 1), DEFAULT_SECRET])
def test_production_settings_refuse_weak_secret(secret):
    with pytest.raises(ValidationError, match="MOTIONSCRIBE_SECRET_KEY"):
        Settings(environment="production", secret_key=secret)


def test_production_settings_accept_strong_secret():
    assert Settings(environment="production", secret_key=STRONG_SECRET).secret_key == STRONG_SECRET


def test_cli_names_the_variable_when_production_secret_is_empty(tmp_path, clean_env):
    clean_env["MOTIONSCRIBE_ENVIRONMENT"] = "production"
    clean_env["MOTIONSCRIBE_SECRET_KEY"] = ""
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "users", "create", "eve", "--role", "admin"]
        + ["--password", "whatever-password", "--data-dir", str(tmp_path / "data")],
        env=clean_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode != 0
    assert "MOTIONSCRIBE_SECRET_KEY" in done.stderr
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "data" / "motionscribe.db").exists()
