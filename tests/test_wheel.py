"""The wheel an operator installs: built from the sdist, installed into a fresh venv, run from an
empty directory with nothing of the repository in reach.

Honest and fast: ``python -m build --no-isolation`` builds the sdist, then the wheel from the
unpacked sdist (so both must carry templates, static files and migrations), with the setuptools
pinned in the test dependencies instead of downloading one. The fresh venv gets the wheel with
``--no-deps``; its dependencies come from this test venv's site-packages through a ``.pth`` line,
which adds that directory to ``sys.path`` without running its ``.pth`` files, so the editable
install of this checkout is not imported: the test checks that ``app`` comes from the venv.
"""

from __future__ import annotations

import os
import re
import signal
import site
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import httpx
import pytest

from tests.utils import REPO_ROOT, free_port

pytestmark = pytest.mark.slow


def _run(args: list[str | Path], **kwargs) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(
        [str(a) for a in args], capture_output=True, text=True, timeout=300, **kwargs
    )
    assert result.returncode == 0, f"{args}:\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    dist = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "build", "--no-isolation", "--outdir", dist, REPO_ROOT])
    (built,) = dist.glob("motionscribe-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A fresh venv holding the wheel; returns its bin directory."""
    venv = tmp_path_factory.mktemp("venv")
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps",
          "--no-index", wheel])  # fmt: skip
    purelib = _run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"])
    dependencies = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (Path(purelib.stdout.strip()) / "zz_test_dependencies.pth").write_text(
        "".join(f"{p}\n" for p in dependencies)
    )
    return venv / "bin"


@pytest.fixture()
def clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    for name in ("DATABASE_URL", "PYTHONPATH", "VIRTUAL_ENV"):
        env.pop(name, None)
    return env


def test_wheel_carries_every_template_static_file_and_migration(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder in ("templates", "static", "migrations"):
        shipped = [
            p.relative_to(REPO_ROOT).as_posix()
            for p in (REPO_ROOT / folder).rglob("*")
            if p.is_file() and "__pycache__" not in p.parts
        ]
        assert shipped, folder
        missing = [p for p in shipped if f"app/_resources/{p}" not in names]
        assert not missing, f"not in the wheel: {missing}"
    assert "app/_resources/alembic.ini" in names
    metadata = zipfile.ZipFile(wheel).read(
        next(n for n in names if n.endswith(".dist-info/METADATA"))
    )
    assert b"License-Expression: Apache-2.0" in metadata


def test_wheel_installed_in_a_fresh_venv_serves_from_an_empty_directory(
    installed, tmp_path, clean_env
):
    workdir = tmp_path / "empty"
    workdir.mkdir()
    where = _run([installed / "python", "-c", "import app; print(app.__file__)"], cwd=workdir)
    assert where.stdout.strip().startswith(str(installed.parent)), where.stdout

    motionscribe = installed / "motionscribe"
    password = "a long enough password"
    _run([motionscribe, "users", "create", "root", "--role", "admin", "--password", password,
          "--data-dir", "data"], cwd=workdir, env=clean_env)  # fmt: skip
    port = free_port()
    server = subprocess.Popen(
        [motionscribe, "serve", "--data-dir", "data", "--port", str(port)],
        cwd=workdir,
        env=clean_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        ready = None
        while ready is None or ready.status_code != 200:
            assert server.poll() is None, server.stdout.read()
            assert time.monotonic() < deadline, f"not ready: {ready and ready.text}"
            time.sleep(0.3)
            try:
                ready = httpx.get(f"{base}/readyz", timeout=5)
            except httpx.HTTPError:
                pass
        checks = ready.json()["checks"]
        assert checks["worker"] == {"ok": True, "detail": "running"}, checks
        assert checks["templates"] == {"ok": True, "detail": "all present"}, checks
        # ...found in the installed package (the path is for the log and this, not /readyz).
        found = _run(
            [installed / "python", "-c",
             "from app.resources import resource_path; print(resource_path('templates'))"],
            cwd=workdir,
        )  # fmt: skip
        assert found.stdout.strip().startswith(str(installed.parent)), found.stdout
        assert str(workdir) not in ready.text and str(installed.parent) not in ready.text

        with httpx.Client(base_url=base, timeout=10) as browser:
            login = browser.get("/login")
            assert login.status_code == 200 and "Sign in" in login.text
            stylesheet = re.search(r'href="([^"]*app\.css)"', login.text).group(1)
            css = browser.get(stylesheet)
            assert css.status_code == 200 and css.headers["content-type"].startswith("text/css")
            assert browser.get("/static/js/api.js").status_code == 200
            form = {"name": "root", "password": password, "next": "/admin"}
            token = re.search(r'name="csrf_token" value="([^"]+)"', login.text)
            if token:  # a sign-in form protected against login CSRF
                form["csrf_token"] = token.group(1)
            signed_in = browser.post("/login", data=form, follow_redirects=True)
            assert signed_in.status_code == 200, signed_in.text
            assert str(signed_in.url).endswith("/admin") and "root" in signed_in.text
    finally:
        server.send_signal(signal.SIGTERM)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
    assert (workdir / "data" / "motionscribe.db").is_file()
