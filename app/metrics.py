"""Prometheus metrics, safe across processes (``serve``, its worker, more serve processes).

Each process writes its samples to files in ``PROMETHEUS_MULTIPROC_DIR`` (prometheus-client's
multiprocess mode; ``serve`` and ``worker`` set it to ``<data dir>/metrics`` unless the
environment already names one), and ``GET /metrics`` sums every process's files. The files are
named ``<kind>_<host>-<pid>.db`` rather than by pid alone, so two containers sharing the data
volume (each its own pid 1) never write the same file. Without the variable (tests, one
process) the samples stay in this process's memory.

What the database knows (queue depth, the oldest queued job, the active model) is read at
scrape time instead of being counted, so it is right however many processes there are.
"""

from __future__ import annotations

import functools
import glob
import logging
import os
import socket
from pathlib import Path
from typing import TYPE_CHECKING

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    REGISTRY,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
    values,
)
from prometheus_client.multiprocess import MultiProcessCollector
from prometheus_client.registry import Collector

if TYPE_CHECKING:
    pass

log = logging.getLogger(__name__)

MULTIPROC_ENV = "PROMETHEUS_MULTIPROC_DIR"
PREFIX = "motionscribe"
CONTENT_TYPE = CONTENT_TYPE_LATEST


@functools.cache
def _host() -> str:
    return socket.gethostname()


def _process_identifier() -> str:
    # Asked on every sample recorded (prometheus-client checks for a fork): no syscall for it.
    return f"{_host()}-{os.getpid()}"


def multiprocess_dir() -> Path | None:
    value = os.environ.get(MULTIPROC_ENV)
    return Path(value) if value else None


def use_multiprocess_dir(path: Path) -> Path:
    """Before any metric is recorded in this process: keep its samples in files under ``path``
    (unless the environment already names a directory, which wins). Child processes inherit
    the choice. Returns the directory in use."""
    if instruments.cache_info().currsize:
        raise RuntimeError("use_multiprocess_dir must come before the first metric is recorded")
    chosen = Path(os.environ.setdefault(MULTIPROC_ENV, str(path)))
    chosen.mkdir(parents=True, exist_ok=True)
    values.ValueClass = values.MultiProcessValue(  # type: ignore[no-untyped-call]
        process_identifier=_process_identifier
    )
    _remove_dead_processes(chosen)
    return chosen


def _remove_dead_processes(path: Path) -> None:
    """Drop the files of this host's processes that are gone (a restart), so the directory stays
    bounded; the counters they held restart, which Prometheus's rate() expects."""
    host = socket.gethostname()
    for file in glob.glob(str(path / f"*_{host}-*.db")):
        pid_text = file.rsplit("-", 1)[-1].removesuffix(".db")
        if pid_text.isdigit() and int(pid_text) != os.getpid() and not _alive(int(pid_text)):
            Path(file).unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


if multiprocess_dir() is not None:  # the variable was set before this module was imported
    values.ValueClass = values.MultiProcessValue(  # type: ignore[no-untyped-call]
        process_identifier=_process_identifier
    )

# Seconds: requests and describe are fast, training is slow.
_FAST_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
_SLOW_BUCKETS = (1.0, 5.0, 15.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0, 7200.0)


class Instruments:
    """The process's metrics. Created on first use, after :func:`use_multiprocess_dir` chose
    where samples go (a metric without labels takes its storage when it is constructed)."""

    def __init__(self) -> None:
        self.requests = Counter(
            f"{PREFIX}_http_requests",
            "HTTP requests by method, route template and status",
            ["method", "route", "status"],
        )
        self.request_seconds = Histogram(
            f"{PREFIX}_http_request_duration_seconds",
            "HTTP request latency by method, route template and status",
            ["method", "route", "status"],
            buckets=_FAST_BUCKETS,
        )
        # A gauge so that multiprocess mode keeps one sample per process (a pid label): how
        # evenly the web processes of ``serve --workers N`` share the requests.
        self.process_requests = Gauge(
            f"{PREFIX}_process_http_requests",
            "HTTP requests answered by this process since it started",
            multiprocess_mode="all",
        )
        self.annotations_created = Counter(
            f"{PREFIX}_annotations_created", "Sentences stored by annotators"
        )
        self.segments_created = Counter(
            f"{PREFIX}_segments_created", "Segments marked by researchers"
        )
        self.describe_seconds = Histogram(
            f"{PREFIX}_describe_duration_seconds",
            "Time to describe one clip with the active model",
            buckets=_FAST_BUCKETS,
        )
        self.jobs = Counter(
            f"{PREFIX}_jobs",
            "Worker jobs run, by kind and outcome (succeeded, retried, failed, released, lost)",
            ["kind", "outcome"],
        )
        self.job_seconds = Histogram(
            f"{PREFIX}_job_duration_seconds",
            "Worker job run time by kind",
            ["kind"],
            buckets=_SLOW_BUCKETS,
        )
        self.training_seconds = Histogram(
            f"{PREFIX}_training_duration_seconds",
            "Training run time, from the worker picking it up to the model activated",
            buckets=_SLOW_BUCKETS,
        )


@functools.cache
def instruments() -> Instruments:
    return Instruments()


# The methods a label may name; any other (a client may send any token as the method) is
# counted as "other", so made-up methods cannot grow the series without bound.
HTTP_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})


def method_label(method: str) -> str:
    return method if method in HTTP_METHODS else "other"


@functools.cache
def _request_series(method: str, route: str, status: int) -> tuple[Counter, Histogram]:
    # labels() validates and locks on every call; the series are few (route templates, not
    # paths), so each is looked up once per process.
    labels = {"method": method, "route": route, "status": str(status)}
    return (
        instruments().requests.labels(**labels),
        instruments().request_seconds.labels(**labels),
    )


def observe_request(*, method: str, route: str, status: int, seconds: float) -> None:
    count, latency = _request_series(method_label(method), route, status)
    count.inc()
    latency.observe(seconds)
    instruments().process_requests.inc()


def render(gauges: Collector | None = None) -> bytes:
    """The Prometheus text exposition of every process's metrics, then ``gauges`` (read at
    scrape time, e.g. ``app.gauges.DatabaseGauges``: this module imports no domain)."""
    registry = CollectorRegistry()
    directory = multiprocess_dir()
    if directory is not None:
        MultiProcessCollector(registry, path=str(directory))  # type: ignore[no-untyped-call]
        text = generate_latest(registry)
    else:
        text = generate_latest(REGISTRY)
    if gauges is None:
        return text
    extra = CollectorRegistry()
    extra.register(gauges)
    return text + generate_latest(extra)
