"""GET /readyz: 200 only when a request could be served; 503 naming what is wrong otherwise."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app import readiness
from app.config import Settings
from app.main import close_app, create_app
from app.migrate import head_revisions, upgrade
from app.training.models import ModelVersion
from tests.utils.databases import drop_postgres_database, fresh_postgres_database


def test_read_readyz_ready_on_a_migrated_database(client):
    response = client.get("/readyz")
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["status"] == "ready"
    checks = body["checks"]
    # No embedded worker registered (as with --no-worker): not checked.
    assert list(checks) == ["database", "migrations", "templates", "model"]
    assert all(c["ok"] for c in checks.values())
    assert checks["model"]["detail"] == "no active model yet"
    assert checks["migrations"]["detail"] == f"at {', '.join(sorted(head_revisions()))}"


def test_read_readyz_not_ready_when_the_embedded_worker_died(client):
    readiness.watch_embedded_worker(lambda: "exited with status 1")
    try:
        response = client.get("/readyz")
    finally:
        readiness.watch_embedded_worker(None)
    assert response.status_code == 503
    assert response.json()["checks"]["worker"] == {"ok": False, "detail": "exited with status 1"}
    readiness.watch_embedded_worker(lambda: None)
    try:
        assert client.get("/readyz").json()["checks"]["worker"]["ok"] is True
    finally:
        readiness.watch_embedded_worker(None)


def test_read_readyz_not_ready_when_the_active_model_cannot_load(client, session_factory):
    with session_factory() as session:
        session.add(ModelVersion(path="gone.msm", sha256="0" * 64, n_symbols=1, is_active=True))
        session.commit()
    response = client.get("/readyz")
    assert response.status_code == 503
    model = response.json()["checks"]["model"]
    assert model["ok"] is False and "gone.msm" in model["detail"], model
    assert client.get("/healthz").status_code == 200  # alive all the same


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_read_readyz_not_ready_before_the_migrations_reach_head(backend, tmp_path):
    if backend == "sqlite":
        url = f"sqlite:///{tmp_path / 'old.db'}"
    else:
        url = fresh_postgres_database()
        if url is None:
            pytest.skip("PostgreSQL not reachable")
    try:
        upgrade(url, "0001")
        app = create_app(
            Settings(data_dir=tmp_path / "data", database_url=url, allowed_hosts=["testserver"]),
            migrate=False,
        )
        with TestClient(app) as client:
            response = client.get("/readyz")
        close_app(app)
        assert response.status_code == 503
        migrations = response.json()["checks"]["migrations"]
        assert migrations["ok"] is False
        assert migrations["detail"].startswith("at 0001, head is ")
    finally:
        if backend == "postgresql":
            drop_postgres_database(url)


def test_read_readyz_not_ready_when_the_database_is_gone(tmp_path):
    url = "postgresql+psycopg://nobody@127.0.0.1:1/none"
    app = create_app(
        Settings(data_dir=tmp_path / "data", database_url=url, allowed_hosts=["testserver"]),
        migrate=False,
    )
    with TestClient(app) as client:
        response = client.get("/readyz")
    assert response.status_code == 503
    checks = response.json()["checks"]
    assert checks["database"]["ok"] is False and checks["migrations"]["ok"] is False
    assert "model" not in checks
