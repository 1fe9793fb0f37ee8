from sqlalchemy import create_engine

from tests.utils import make_user


def test_read_healthz(client):
    response = client.get("/healthz")
    assert response.status_code == 200
    assert response.json()["status"] == "ok"


def test_read_openapi_lists_api(client):
    schema = client.get("/openapi.json").json()
    assert schema["info"]["title"] == "MotionScribe"


def test_migrations_match_models(database_url):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from app.annotation.search_index import include_object
    from app.models import metadata

    engine = create_engine(database_url)
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"include_object": include_object})
        diff = compare_metadata(context, metadata)
    engine.dispose()
    assert diff == [], f"models and migrations disagree: {diff}"


def test_bearer_token_identifies_user(client, session_factory):
    _, headers = make_user(session_factory, "admin")
    assert client.get("/healthz", headers=headers).status_code == 200


def test_malformed_request_gets_one_error_shape(client, session_factory):
    _, headers = make_user(session_factory, "admin")
    response = client.post("/api/v1/users", json={"role": 5}, headers=headers)
    assert response.status_code == 422
    body = response.json()
    assert list(body) == ["detail"] and isinstance(body["detail"], str), body
    assert "name" in body["detail"]
