"""Log set-up for every process, and the request id that ties a request to the jobs it made.

``configure_logging`` installs one handler on the root logger: text for people (the default) or
one JSON object a line for log shippers (``--log-format json``). Each record carries the
request id of the request (or job) being served, from a context variable the middleware sets;
the text format shows it as ``[req=...]`` when there is one.
"""

from __future__ import annotations

import json
import logging
import re
import sys
import uuid
from contextvars import ContextVar
from datetime import UTC, datetime
from typing import Any

LOG_FORMATS = frozenset({"text", "json"})
# How serve tells the worker process it starts to log (the same level and format as itself).
LOG_LEVEL_ENV = "MOTIONSCRIBE_LOG_LEVEL"
LOG_FORMAT_ENV = "MOTIONSCRIBE_LOG_FORMAT"
TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
# A client's X-Request-ID is kept when it is this short and tame (it lands in logs and headers).
REQUEST_ID_PATTERN = re.compile(r"[A-Za-z0-9._:\-]{1,128}")

_request_id: ContextVar[str | None] = ContextVar("request_id", default=None)

# Attributes every LogRecord has; anything else was passed with ``extra=`` and goes into JSON.
_RECORD_ATTRIBUTES = frozenset(vars(logging.makeLogRecord({}))) | {
    "message",
    "asctime",
    "request_id",
    "taskName",
}


def current_request_id() -> str | None:
    """The id of the request (or of the request behind the job) being served, if any."""
    return _request_id.get()


def set_request_id(request_id: str | None) -> object:
    """Make ``request_id`` current; returns a token for :func:`reset_request_id`."""
    return _request_id.set(request_id)


def reset_request_id(token: object) -> None:
    _request_id.reset(token)  # type: ignore[arg-type]


def accept_request_id(header: str | None) -> str:
    """The client's X-Request-ID if it is usable, else a fresh one."""
    if header and REQUEST_ID_PATTERN.fullmatch(header):
        return header
    return uuid.uuid4().hex


_base_record_factory = logging.getLogRecordFactory()


def _record_with_request_id(*args: Any, **kwargs: Any) -> logging.LogRecord:
    # Stamped when the record is made, in the thread and context that logged it, so every
    # handler (ours, a test's capture) sees the id.
    record = _base_record_factory(*args, **kwargs)
    record.request_id = _request_id.get()
    return record


logging.setLogRecordFactory(_record_with_request_id)


# Control characters, CR and LF above all, in a message: whoever chose them (a request path, a
# clip name) could otherwise start a line that reads as a record of its own. JSON escapes them.
_CONTROL_CHARACTERS = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def escape_controls(text: str) -> str:
    """``text`` with each control character written as its escape (``\\n``, ``\\x1b``)."""
    return _CONTROL_CHARACTERS.sub(
        lambda found: found.group().encode("unicode_escape").decode("ascii"), text
    )


class TextFormatter(logging.Formatter):
    """One line a record (a traceback follows on lines of its own), ``[req=...]`` at its end."""

    def __init__(self) -> None:
        super().__init__(TEXT_FORMAT)

    def formatMessage(self, record: logging.LogRecord) -> str:  # noqa: N802 - logging's name
        return escape_controls(super().formatMessage(record))

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        request_id = getattr(record, "request_id", None)
        if request_id and "\n" not in line:
            line += f" [req={request_id}]"
        elif request_id:  # keep the traceback below the line it belongs to
            first, _, rest = line.partition("\n")
            line = f"{first} [req={request_id}]\n{rest}"
        return line


class JsonFormatter(logging.Formatter):
    """One JSON object a line: time, level, logger, message, request_id, extra fields."""

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
            "request_id": getattr(record, "request_id", None),
        }
        for key, value in vars(record).items():
            if key not in _RECORD_ATTRIBUTES and not key.startswith("_") and key != "color_message":
                entry[key] = value
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str, ensure_ascii=False)


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is at the time (a test's capture, a redirect)."""

    @property
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, _value: Any) -> None:
        pass


def configure_logging(level: int, log_format: str = "text") -> None:
    """Send every logger's records at ``level`` and above to stderr in ``log_format``."""
    if log_format not in LOG_FORMATS:
        raise ValueError(f"log format must be one of {sorted(LOG_FORMATS)} (got {log_format!r})")
    handler = _StderrHandler()
    handler.setFormatter(JsonFormatter() if log_format == "json" else TextFormatter())
    root = logging.getLogger()
    for old in [h for h in root.handlers if isinstance(h, _StderrHandler)]:
        root.removeHandler(old)  # ours from an earlier call; others' handlers stay
    root.addHandler(handler)
    root.setLevel(level)
    # uvicorn's own loggers: through our handler (log_config=None), its access log replaced by
    # ours, its level following ours.
    for name in ("uvicorn", "uvicorn.error"):
        logging.getLogger(name).handlers.clear()
        logging.getLogger(name).propagate = True
    logging.getLogger("uvicorn.access").disabled = True
    # Libraries that are chatty at INFO stay at WARNING unless -v asked for DEBUG.
    for name in ("numba", "distributed", "asyncio", "httpx", "alembic.runtime.plugins"):
        logging.getLogger(name).setLevel(logging.WARNING if level > logging.DEBUG else level)
    # Of Alembic's INFO lines only "Running upgrade a -> b" tells an operator something.
    migration = logging.getLogger("alembic.runtime.migration")
    if not any(isinstance(f, _OnlyMigrationSteps) for f in migration.filters):
        migration.addFilter(_OnlyMigrationSteps())


class _OnlyMigrationSteps(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno > logging.INFO or record.getMessage().startswith("Running ")
