"""`motionscribe users create/token`: the first admin and its token, on the embedded default."""

import pytest
from fastapi.testclient import TestClient

from app.cli.main import main
from app.config import Settings, get_settings
from app.main import close_app, create_app


@pytest.fixture()
def data_dir(tmp_path, monkeypatch):
    """A fresh data directory; the CLI's SQLite lives in it (no DATABASE_URL)."""
    monkeypatch.delenv("DATABASE_URL", raising=False)
    # The CLI writes --data-dir into the environment; monkeypatch puts it back afterwards.
    monkeypatch.setenv("MOTIONSCRIBE_DATA_DIR", str(tmp_path / "unused"))
    yield tmp_path / "data"
    get_settings.cache_clear()


def _me(data_dir, token):
    app = create_app(Settings(data_dir=data_dir, allowed_hosts=["testserver"]))
    try:
        with TestClient(app) as client:
            return client.get("/api/v1/auth/me", headers={"Authorization": f"Bearer {token}"})
    finally:
        close_app(app)


def test_users_create_admin_prints_working_token_last(data_dir, capsys):
    code = main(
        ["users", "create", "root", "--role", "admin", "--data-dir", str(data_dir), "--token"]
    )
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) >= 2 and "root" in lines[0]
    token = lines[-1]
    assert token.startswith("ms_") and token == token.strip() and " " not in token
    assert (data_dir / "motionscribe.db").is_file()
    response = _me(data_dir, token)
    assert response.status_code == 200, response.text
    assert response.json()["user"] | {"id": 0, "created_at": ""} == {
        "id": 0,
        "name": "root",
        "role": "admin",
        "is_active": True,
        "created_at": "",
    }


def test_users_create_without_token_prints_no_token(data_dir, capsys):
    assert main(["users", "create", "ann", "--role", "annotator", "--data-dir", str(data_dir)]) == 0
    out = capsys.readouterr().out
    assert "ms_" not in out and "annotator ann" in out


def test_users_create_bad_role_fails_with_message(data_dir, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["users", "create", "root", "--role", "superuser", "--data-dir", str(data_dir)])
    assert exit_info.value.code != 0
    err = capsys.readouterr().err
    assert "--role" in err and "superuser" in err


def test_users_create_duplicate_name_exits_1(data_dir, capsys):
    args = ["users", "create", "root", "--role", "admin", "--data-dir", str(data_dir)]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "already exists" in err and "root" in err


def test_users_token_issues_another_working_token(data_dir, capsys):
    main(["users", "create", "api", "--role", "researcher", "--data-dir", str(data_dir)])
    capsys.readouterr()
    assert main(["users", "token", "api", "--data-dir", str(data_dir)]) == 0
    token = capsys.readouterr().out.splitlines()[-1]
    response = _me(data_dir, token)
    assert response.status_code == 200 and response.json()["user"]["role"] == "researcher"
    assert main(["users", "token", "nobody", "--data-dir", str(data_dir)]) == 1
    assert "no user 'nobody'" in capsys.readouterr().err


def test_migrate_brings_a_database_to_head_and_check_says_so(data_dir, capsys):
    from app.migrate import head_revisions

    (head,) = head_revisions()
    assert main(["migrate", "--check", "--data-dir", str(data_dir)]) == 1
    assert "never migrated" in capsys.readouterr().err
    assert main(["migrate", "--data-dir", str(data_dir)]) == 0
    assert capsys.readouterr().out.strip() == f"database migrated from empty to {head}"
    assert main(["migrate", "--data-dir", str(data_dir)]) == 0
    assert capsys.readouterr().out.strip() == f"already at {head}"
    assert main(["migrate", "--check", "--data-dir", str(data_dir)]) == 0


def test_users_create_if_missing_leaves_an_existing_user_and_says_so(data_dir, capsys):
    """README's first command creates the admin on every run: the second run is no failure."""
    command = ["users", "create", "admin", "--role", "admin", "--data-dir", str(data_dir)]
    assert main([*command, "--password", "change-me-now", "--if-missing"]) == 0
    assert "created admin admin" in capsys.readouterr().out
    assert main([*command, "--password", "another-one-9", "--if-missing"]) == 0
    out = capsys.readouterr().out
    assert out == "admin admin exists already: left as it is\n"
    assert "error" not in out.lower()
    # Without the flag it is still an error, and the password was not changed by either run.
    assert main([*command, "--password", "another-one-9"]) != 0
    assert "already exists" in capsys.readouterr().err
    app = create_app(Settings(data_dir=data_dir, allowed_hosts=["testserver"]))
    try:
        with TestClient(app) as client:
            # Still the first password: README's, which asks for a new one at sign-in.
            first = client.post(
                "/api/v1/auth/login", json={"name": "admin", "password": "change-me-now"}
            )
            assert first.status_code == 403 and "choose a new one" in first.text
            later = client.post(
                "/api/v1/auth/login", json={"name": "admin", "password": "another-one-9"}
            )
            assert later.status_code == 401
    finally:
        close_app(app)
