"""Settings from the environment (prefix ``MOTIONSCRIBE_``) and ``.env``; read once, cached.

Only main.py, db.py, cli.py, worker/main.py and migrations/env.py read settings; everything else
gets values as arguments.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_SECRET = "change-me-local-only"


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

    upload_max_bytes: int = 200 * 1024 * 1024
    subject_words: list[str] = ["a person", "he", "she", "someone"]

    # Rate limits per user and minute (admin tokens are exempt).
    login_per_minute: int = 10
    annotations_per_minute: int = 60

    # Sentence quality checks.
    sentence_min_words: int = 3
    sentence_max_chars: int = 300

    # Worker.
    job_lease_s: float = 60.0
    job_max_attempts: int = 3
    worker_poll_s: float = 1.0
    auto_train_threshold: int = 50  # new (segment, sentence) pairs that trigger a training run
    train_config: str = "default"
    # DescriberConfig fields set over the run's preset (JSON): '{"n_states": 8, "n_iter": 5}'.
    train_overrides: dict[str, Any] = {}
    train_jobs: int = 1
    dask_scheduler: str | None = None

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'motionscribe.db').resolve()}"

    @property
    def media_dir(self) -> Path:
        return self.data_dir / "media"

    @property
    def models_dir(self) -> Path:
        return self.data_dir / "models"

    @model_validator(mode="after")
    def _refuse_default_secret(self) -> Settings:
        if self.environment != "local" and self.secret_key == DEFAULT_SECRET:
            raise ValueError(
                "MOTIONSCRIBE_SECRET_KEY must be set to a private value outside local use"
            )
        return self


@lru_cache
def get_settings() -> Settings:
    return Settings()
