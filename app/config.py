"""Settings from the environment (prefix ``MOTIONSCRIBE_``) and ``.env``; read once, cached.

Only main.py, db.py, cli/, worker/main.py and migrations/env.py read settings; routes and pages
get them through ``SettingsDep`` (app/deps.py), the worker's jobs through ``worker.jobs.run_place``
and ``job_arguments``; services and the core get plain values as arguments.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from app.motion.bvh import BVHLimits

DEFAULT_SECRET = "change-me-local-only"
SECRET_MIN_CHARS = 32
LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})
MAKE_SECRET_HINT = (
    "make one with: export MOTIONSCRIBE_SECRET_KEY=$(python3 -c "
    "'import secrets; print(secrets.token_urlsafe(32))')"
)


def secret_problem(secret_key: str) -> str | None:
    """Why ``secret_key`` cannot sign cookies that strangers can reach, or None if it can.

    The default is public (it is in this file), and a short secret can be guessed offline from
    one signed cookie.
    """
    if secret_key == DEFAULT_SECRET:
        return "MOTIONSCRIBE_SECRET_KEY is not set (the built-in default is public)"
    if len(secret_key) < SECRET_MIN_CHARS:
        return (
            f"MOTIONSCRIBE_SECRET_KEY is {len(secret_key)} characters; "
            f"it must be at least {SECRET_MIN_CHARS}"
        )
    return None


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="MOTIONSCRIBE_", env_file=".env", extra="ignore", populate_by_name=True
    )

    data_dir: Path = Path("motionscribe-data")
    # Empty = SQLite inside data_dir. Production: postgresql+psycopg://user:pw@host/db
    database_url: str = Field("", validation_alias="DATABASE_URL")
    secret_key: str = DEFAULT_SECRET
    # Refuse the default secret unless the service only listens locally (serve sets this).
    environment: str = "local"  # local | production

    # GET /metrics answers only "Authorization: Bearer <this>"; empty = /metrics is off (404).
    metrics_token: str = ""
    # The names clients may send as Host ("*.example.org" for subdomains, "*" for any): other
    # Host headers get 400, so a DNS-rebinding page cannot drive a loopback instance. Comma-
    # separated in the environment. Empty: the loopback names (serve adds the host it binds).
    allowed_hosts: Annotated[list[str], NoDecode] = Field(default_factory=list)

    upload_max_bytes: int = 200 * 1024 * 1024
    subject_words: list[str] = ["a person", "he", "she", "someone"]
    # How /tasks/next picks a clip: least-annotated | random | uncertain (task_scoring.STRATEGIES).
    task_strategy: Literal["least-annotated", "random", "uncertain"] = "least-annotated"
    task_coverage_floor: int = Field(
        default=2, ge=0
    )  # "uncertain": sentences every clip gets first
    # Gold tasks a new annotator does first, told how their sentence compares (app.annotation.gold).
    gold_tasks: int = Field(default=3, ge=0, le=100)
    # When the annotate page offers the model's sentence as a draft (app.annotation.drafts).
    draft_mode: Literal["off", "after-typing", "always"] = "off"
    # What training makes of accepted drafts: exclude | once | include (drafts.DRAFT_POLICIES).
    train_drafts: Literal["exclude", "once", "include"] = "exclude"

    # Rate limits per minute: failed sign-ins per (name, address) (5x that per address),
    # sentences per user (admins exempt), describe calls per user.
    login_per_minute: int = 10
    annotations_per_minute: int = 60
    describe_per_minute: int = 30
    describe_concurrency: int = 2  # describe calls running at once, per web process (one a user)
    # Describe uploads held at once per web process (each counted before it is read), and how
    # long one may take before it stops with 503.
    describe_budget_bytes: int = 512 * 1024 * 1024
    describe_timeout_s: float = Field(default=30.0, gt=0)
    # Describe shows an annotator only meanings this many different annotators wrote (the
    # crowd's agreement, never one annotator's words); researchers and admins see all.
    min_authors: int = Field(default=2, ge=1)
    # Where rate limits are counted: empty = this database; redis://host:6379/0 = Redis.
    redis_url: str = ""
    session_max_age_s: float = 14 * 24 * 3600.0

    # Request size and BVH limits, checked before the heavy work.
    json_body_max_bytes: int = 1024 * 1024
    bvh_max_joints: int = 1000
    bvh_max_channels: int = 6000
    bvh_max_values: int = 50_000_000  # frames x channels (400 MB as float64)
    # One clip's length: a render holds the only worker for ~1/10 of the clip's duration.
    bvh_max_frames: int = 144_000  # 20 min at 120 fps
    bvh_max_duration_s: float = 20 * 60.0

    # Sentence quality checks.
    sentence_min_words: int = 3
    sentence_max_chars: int = 300

    # Worker.
    job_lease_s: float = 60.0
    job_max_attempts: int = 3
    worker_poll_s: float = 1.0
    # The job queue's backend (app.jobs.queue.BACKENDS): database = the jobs table, polled
    # every worker_poll_s; notify = the same table, and PostgreSQL's LISTEN/NOTIFY wakes an
    # idle worker as soon as a job is committed (on SQLite the worker polls).
    job_queue: str = "database"
    auto_train_threshold: int = 50  # new (segment, sentence) pairs that trigger a training run
    # ... or this many minutes after the last run, if a pair has arrived since (0 = off).
    auto_train_minutes: float = 0.0
    train_config: str = "default"
    # DescriberConfig fields set over the run's preset (JSON): '{"n_states": 8, "n_iter": 5}'.
    train_overrides: dict[str, Any] = {}
    train_jobs: int = 1
    dask_scheduler: str | None = None
    # Set by `serve` for its web processes: where its worker supervisor writes the worker's
    # state (/healthz). Empty: no embedded worker (--no-worker, or a separate `worker`).
    worker_status_file: str = ""
    worker_restart_backoff_s: float = 1.0  # first delay before restarting a dead worker

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'motionscribe.db').resolve()}"

    @property
    def bvh_limits(self) -> BVHLimits:
        return BVHLimits(
            max_joints=self.bvh_max_joints,
            max_channels=self.bvh_max_channels,
            max_values=self.bvh_max_values,
            max_frames=self.bvh_max_frames,
            max_duration_s=self.bvh_max_duration_s,
        )

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _split_hosts(cls, value: object) -> object:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @property
    def allowed_host_names(self) -> frozenset[str]:
        return frozenset(h.lower() for h in self.allowed_hosts) or LOOPBACK_HOSTS

    @property
    def media_dir(self) -> Path:
        return self.data_dir / "media"

    @property
    def models_dir(self) -> Path:
        return self.data_dir / "models"

    @model_validator(mode="after")
    def _refuse_weak_secret(self) -> Settings:
        if self.environment != "local":
            problem = secret_problem(self.secret_key)
            if problem:
                raise ValueError(
                    f"{problem} (MOTIONSCRIBE_ENVIRONMENT={self.environment}); {MAKE_SECRET_HINT}"
                )
        return self


@lru_cache
def get_settings() -> Settings:
    return Settings()  # type: ignore[call-arg]  # every field has a default; mypy's plugin-free view does not see the alias
