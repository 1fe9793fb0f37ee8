"""Behind a reverse proxy: ``serve --forwarded-allow-ips`` trusts X-Forwarded-For/-Proto from
the proxy alone (Secure cookies over https, rate limits per real client), ``--root-path`` puts
the proxy's prefix into generated URLs. Real ``serve`` processes, since uvicorn does the work."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

pytestmark = pytest.mark.slow


def _env(tmp_path: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSCRIBE_")}
    env.pop("DATABASE_URL", None)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parent.parent)
    # Per name 2 sign-ins a minute, per address 10 (LOGIN_IP_FACTOR).
    env["MOTIONSCRIBE_LOGIN_PER_MINUTE"] = "2"
    return env


def _serve(data_dir: Path, env: dict[str, str], *options: str) -> tuple[subprocess.Popen, str]:
    server = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--data-dir", str(data_dir), "--port", "0",
         "--no-worker", *options],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    for line in server.stdout:
        found = re.search(r"listening on (http://\S+)", line)
        if found:
            base = found.group(1)
            break
        assert time.monotonic() < deadline
    else:
        raise AssertionError("serve exited before listening")
    while True:
        try:
            if httpx.get(f"{base}/readyz", timeout=5).status_code == 200:
                return server, base
        except httpx.HTTPError:
            pass
        assert server.poll() is None and time.monotonic() < deadline
        time.sleep(0.2)


def _stop(server: subprocess.Popen) -> None:
    server.terminate()
    try:
        server.wait(timeout=30)
    except subprocess.TimeoutExpired:
        server.kill()


def _login(base: str, name: str, password: str, **headers: str) -> httpx.Response:
    return httpx.post(
        f"{base}/login",
        data={"name": name, "password": password, "next": "/"},
        headers={k.replace("_", "-"): v for k, v in headers.items()},
        timeout=10,
    )


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("proxy") / "data"
    created = subprocess.run(
        [sys.executable, "-m", "app.cli", "users", "create", "root", "--role", "admin",
         "--password", "a long enough password", "--data-dir", str(data_dir)],
        env=_env(data_dir), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert created.returncode == 0, created.stderr
    return data_dir


def test_trusted_proxy_gives_secure_cookies_real_addresses_and_the_prefix(data_dir):
    server, base = _serve(
        data_dir, _env(data_dir), "--forwarded-allow-ips", "127.0.0.1", "--root-path", "/ms"
    )
    try:
        https = _login(
            base, "root", "a long enough password",
            X_Forwarded_Proto="https", X_Forwarded_For="203.0.113.7",
        )  # fmt: skip
        assert https.status_code == 303, https.text
        assert "; secure" in https.headers["set-cookie"].lower()
        plain = _login(base, "root", "a long enough password", X_Forwarded_For="203.0.113.8")
        assert plain.status_code == 303
        assert "secure" not in plain.headers["set-cookie"].lower()

        # The limiter counts the client behind the proxy, not the proxy: one address runs out
        # of sign-in attempts (10 a minute here), the next client is not affected.
        for i in range(10):
            wrong = _login(base, f"nobody-{i}", "wrong", X_Forwarded_For="198.51.100.1")
            assert wrong.status_code == 401, (i, wrong.status_code)
        assert _login(base, "nobody-x", "wrong", X_Forwarded_For="198.51.100.1").status_code == 429
        assert _login(base, "nobody-y", "wrong", X_Forwarded_For="198.51.100.2").status_code == 401

        # --root-path: generated URLs carry the proxy's prefix.
        page = httpx.get(f"{base}/login", timeout=10).text
        assert re.search(r'href="[^"]*/ms/static/css/app\.css"', page), page
        assert httpx.get(f"{base}/openapi.json", timeout=10).json()["servers"] == [{"url": "/ms"}]
    finally:
        _stop(server)


def test_untrusted_peer_cannot_claim_https_or_another_address(data_dir):
    server, base = _serve(data_dir, _env(data_dir), "--forwarded-allow-ips", "10.9.9.9")
    try:
        spoofed = _login(
            base, "root", "a long enough password",
            X_Forwarded_Proto="https", X_Forwarded_For="203.0.113.9",
        )  # fmt: skip
        assert spoofed.status_code == 303
        assert "secure" not in spoofed.headers["set-cookie"].lower()
        # Every failed attempt counts against the real peer (127.0.0.1) whatever it claims
        # (a sign-in that succeeds is not counted): 10 failures, then 429.
        codes = [
            _login(base, f"other-{i}", "wrong", X_Forwarded_For=f"192.0.2.{i}").status_code
            for i in range(11)
        ]
        assert codes == [401] * 10 + [429], codes
    finally:
        _stop(server)
