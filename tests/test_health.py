from sqlalchemy import create_engine

from tests.utils import make_user


def test_read_healthz(client):
    response = client.get("/healthz")
    assert response.status_code == 200
    assert response.json()["status"] == "ok"


def test_read_openapi_lists_api(client):
    schema = client.get("/openapi.json").json()
    assert schema["info"]["title"] == "MotionScribe"
    paths = schema["paths"]
    for path in ("/api/v1/clips", "/api/v1/tasks/next", "/api/v1/describe", "/api/v1/import"):
        assert path in paths, path
    assert not any(p.startswith("/clips") for p in paths)  # the pages are not API


def test_migrations_match_models(database_url):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from app.annotation.search_index import include_object
    from app.models import metadata

    engine = create_engine(database_url)
    with engine.connect() as connection:
        context = MigrationContext.configure(
            connection, opts={"include_object": include_object, "compare_type": True}
        )
        diff = compare_metadata(context, metadata)
    engine.dispose()
    assert diff == [], f"models and migrations disagree: {diff}"


def test_bearer_token_identifies_user(client, session_factory):
    user, headers = make_user(session_factory, "admin")
    me = client.get("/api/v1/auth/me", headers=headers)
    assert me.status_code == 200 and me.json()["user"]["name"] == user.name
    assert me.json()["auth"] == "token"
    assert client.get("/api/v1/auth/me").status_code == 401


def test_malformed_request_gets_one_error_shape(client, session_factory):
    _, headers = make_user(session_factory, "admin")
    response = client.post("/api/v1/users", json={"role": 5}, headers=headers)
    assert response.status_code == 422
    body = response.json()
    assert list(body) == ["detail"] and isinstance(body["detail"], str), body
    assert "name" in body["detail"]
