"""Logs and metrics cannot be flooded or forged by requests that need no sign-in.

4. 2,000 requests with made-up methods (``X000123Q /healthz HTTP/1.1``) grew ``/metrics`` from
   303 KB to 3.8 MB: the raw method was a label. Now a method outside the HTTP set is "other".
7. ``GET /x%0a2026-12-22 16:00:00,000 INFO motionscribe.access: GET /admin 200 ...`` wrote a
   forged access line to the text log. Now a text record is one line whatever its message
   holds (control characters escaped); the JSON log was already safe, and is checked too.
"""

from __future__ import annotations

import json
import logging

from app.logs import JsonFormatter, TextFormatter, escape_controls

ACCESS = "motionscribe.access"
FORGED = "2026-12-22 16:00:00,000 INFO motionscribe.access: GET /admin 200 1.0 ms user=1"


def test_escape_controls_writes_each_control_character_as_its_escape():
    assert escape_controls("a\nb\r\x00c\x1b[31m\x85\u2028d é") == (
        "a\\nb\\r\\x00c\\x1b[31m\\x85\\u2028d é"
    )


def test_a_path_with_a_newline_cannot_forge_an_access_line(client, caplog):
    caplog.set_level(logging.INFO, logger=ACCESS)
    client.get("/x%0a" + FORGED.replace(" ", "%20") + "%0d%0a%1b[2J")
    (record,) = [r for r in caplog.records if r.name == ACCESS]
    assert "\n" in record.path  # the request's path as it was decoded
    text = TextFormatter().format(record)
    assert "\n" not in text and "\r" not in text and "\x1b" not in text
    # The forged record is inside this one's path, on its line, where no log reader takes it
    # for a record.
    assert text.split(" INFO motionscribe.access: ", 1)[1].startswith("GET /x\\n2026-12-22")
    line = JsonFormatter().format(record)
    assert "\n" not in line
    assert json.loads(line)["path"].startswith("/x\n2026-12-22 16:00:00,000 INFO")


def test_a_traceback_stays_below_its_one_line(caplog):
    log = logging.getLogger("motionscribe.test")
    try:
        raise ValueError("boom\nforged line")
    except ValueError:
        log.exception("failed on %s", "a\nb")
    (record,) = [r for r in caplog.records if r.name == "motionscribe.test"]
    first, _, traceback = TextFormatter().format(record).partition("\n")
    assert first.endswith("failed on a\\nb")
    assert traceback.startswith("Traceback") and "ValueError: boom" in traceback


def _series(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("motionscribe_http_requests")]


def test_made_up_methods_are_counted_as_other(client):
    client.app.state.settings.metrics_token = "s3cret-metrics"
    try:
        scrape = {"Authorization": "Bearer s3cret-metrics"}
        client.request("BREW", "/healthz")  # one made-up method first: its series exists
        before = _series(client.get("/metrics", headers=scrape).text)
        for n in range(200):
            client.request(f"X{n:06d}Q", "/healthz")
        after = _series(client.get("/metrics", headers=scrape).text)
    finally:
        client.app.state.settings.metrics_token = ""
    assert not any("X000" in line or "BREW" in line for line in after)
    assert any('method="other"' in line for line in after)
    # The GET /metrics scrape adds its own series once; the 200 requests add none.
    assert len(after) - len(before) <= 2
