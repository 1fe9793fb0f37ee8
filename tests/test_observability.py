"""Request ids, the access log line and /metrics, in process (the multi-process run is in
tests/test_serve.py)."""

from __future__ import annotations

import json
import logging

import pytest

from app import metrics
from app.demo.synthetic import make_clip
from app.jobs.models import Job
from app.logs import JsonFormatter, TextFormatter
from tests.utils import make_user

ACCESS = "motionscribe.access"


def _upload(client, headers, rng, name="walk.bvh"):
    data = make_clip("walk", rng=rng).encode()
    return client.post("/api/v1/clips", files={"file": (name, data)}, headers=headers)


def test_request_id_is_echoed_or_made(client):
    given = client.get("/healthz", headers={"X-Request-ID": "lb-7f3a.2"})
    assert given.headers["x-request-id"] == "lb-7f3a.2"
    made = client.get("/healthz").headers["x-request-id"]
    assert len(made) == 32 and made != client.get("/healthz").headers["x-request-id"]
    # Something unfit for a log line or a header is replaced, not echoed.
    odd = client.get("/healthz", headers={"X-Request-ID": "a b\tc" + "x" * 200})
    assert odd.headers["x-request-id"] != "a b\tc" + "x" * 200
    assert len(odd.headers["x-request-id"]) == 32


def test_access_line_names_method_path_status_time_user_and_request(
    client, session_factory, caplog
):
    user, headers = make_user(session_factory, "researcher")
    caplog.set_level(logging.INFO, logger=ACCESS)
    client.get("/api/v1/clips/999", headers={**headers, "X-Request-ID": "req-42"})
    (record,) = [r for r in caplog.records if r.name == ACCESS]
    assert record.getMessage().startswith("GET /api/v1/clips/999 404 ")
    assert record.getMessage().endswith(f" ms user={user.id}")
    assert record.request_id == "req-42" and record.route == "/api/v1/clips/{clip_id}"
    assert record.status == 404 and record.user_id == user.id and record.duration_ms >= 0
    assert TextFormatter().format(record).endswith(f"user={user.id} [req=req-42]")
    entry = json.loads(JsonFormatter().format(record))
    assert entry["request_id"] == "req-42" and entry["method"] == "GET"
    assert entry["path"] == "/api/v1/clips/999" and entry["status"] == 404
    assert entry["level"] == "INFO" and entry["logger"] == ACCESS

    caplog.clear()
    client.get("/healthz")  # anonymous
    (record,) = [r for r in caplog.records if r.name == ACCESS]
    assert record.getMessage().endswith(" ms user=-") and record.user_id is None


def test_job_queued_by_a_request_carries_its_id(client, session_factory, rng):
    _, headers = make_user(session_factory, "researcher")
    response = _upload(client, {**headers, "X-Request-ID": "upload-1"}, rng)
    assert response.status_code == 201, response.text
    with session_factory() as session:
        (job,) = session.query(Job).all()
    assert job.kind == "render" and job.request_id == "upload-1"


def test_worker_logs_a_job_under_its_request_id(client, session_factory, settings, rng, caplog):
    from worker.main import Worker

    _, headers = make_user(session_factory, "researcher")
    assert _upload(client, {**headers, "X-Request-ID": "upload-2"}, rng).status_code == 201
    worker = Worker(session_factory=session_factory, settings=settings)
    caplog.set_level(logging.INFO)
    assert worker.run_once()
    lines = [r for r in caplog.records if r.name in {"worker.main", "worker.jobs"}]
    assert any("rendered" in r.getMessage() for r in lines), [r.getMessage() for r in lines]
    assert {r.request_id for r in lines} == {"upload-2"}


def _scrape(client, token="s3cret-metrics"):
    return client.get("/metrics", headers={"Authorization": f"Bearer {token}"})


def test_metrics_off_without_a_token(client):
    assert client.get("/metrics").status_code == 404
    assert _scrape(client).status_code == 404


@pytest.fixture()
def metrics_client(client):
    client.app.state.settings.metrics_token = "s3cret-metrics"
    yield client
    client.app.state.settings.metrics_token = ""


def _sample(text, name, **labels):
    """The value of one sample line of the exposition, or None."""
    want = ",".join(f'{k}="{v}"' for k, v in sorted(labels.items()))
    for line in text.splitlines():
        if line.startswith("#"):
            continue
        metric, _, value = line.rpartition(" ")
        if "{" in metric:
            metric_name, _, rest = metric.partition("{")
            got = ",".join(sorted(rest.rstrip("}").split(",")))
        else:
            metric_name, got = metric, ""
        if metric_name == name and got == want:
            return float(value)
    return None


def test_metrics_need_the_bearer_token(metrics_client):
    assert metrics_client.get("/metrics").status_code == 401
    wrong = _scrape(metrics_client, token="guess")
    assert wrong.status_code == 401 and wrong.headers["www-authenticate"] == "Bearer"
    assert wrong.json() == {"detail": "send Authorization: Bearer <MOTIONSCRIBE_METRICS_TOKEN>"}
    assert _scrape(metrics_client).status_code == 200


def test_metrics_count_requests_annotations_and_the_queue(metrics_client, session_factory, rng):
    client = metrics_client
    before = _scrape(client).text
    _, researcher = make_user(session_factory, "researcher")
    _, annotator = make_user(session_factory, "annotator")
    clip_id = _upload(client, researcher, rng).json()["id"]
    for _ in range(2):
        created = client.post(
            f"/api/v1/clips/{clip_id}/annotations",
            json={"time_s": 0.5, "subject": "a person", "sentence": "a person walks forward"},
            headers=annotator,
        )
        assert created.status_code == 201, created.text
    client.get(f"/api/v1/clips/{clip_id}", headers=researcher)
    response = _scrape(client)
    assert response.headers["content-type"].startswith("text/plain")
    text = response.text

    def grew(name, **labels):
        return (_sample(text, name, **labels) or 0) - (_sample(before, name, **labels) or 0)

    assert grew("motionscribe_annotations_created_total") == 2
    route = {"method": "POST", "route": "/api/v1/clips/{clip_id}/annotations", "status": "201"}
    assert grew("motionscribe_http_requests_total", **route) == 2
    assert grew("motionscribe_http_request_duration_seconds_count", **route) == 2
    read = {"method": "GET", "route": "/api/v1/clips/{clip_id}", "status": "200"}
    assert grew("motionscribe_http_requests_total", **read) == 1
    # Raw paths (ids) never become labels.
    assert f"/api/v1/clips/{clip_id}" not in text
    # From the database: the clip's render job waits; no model yet.
    assert _sample(text, "motionscribe_jobs_queued", kind="render") == 1
    assert _sample(text, "motionscribe_jobs_queued", kind="train") == 0
    assert _sample(text, "motionscribe_job_queue_oldest_age_seconds") >= 0
    assert _sample(text, "motionscribe_active_model_version") == 0
    assert metrics.instruments() is metrics.instruments()
