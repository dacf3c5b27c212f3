"""Service settings: environment (``HULLSKEL_*``) first, CLI flags override."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Everything the service reads from its environment; ``Settings(**flags)`` overrides."""

    model_config = SettingsConfigDict(env_prefix="HULLSKEL_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Path("hullskel-data")
    workers: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1, le=256)
    executor: Literal["process", "thread", "dask"] = "process"
    dask_address: str | None = Field(
        None, description="Dask scheduler (tcp://host:8786) for executor=dask"
    )
    job_fn: str = "hullskel.worker.pipeline:run_job"
    warm_up: bool = True
    max_queue: int = Field(
        256, ge=1, description="queued jobs beyond which POST /v1/jobs answers 429"
    )
    max_body_bytes: int = Field(64 * 1024 * 1024, ge=1024)
    max_wait_s: float = 30.0
    drain_s: float = Field(
        20.0,
        ge=0,
        description="on SIGTERM, seconds the running jobs get to finish before the workers "
        "stop (the rest run again at the next start; queued jobs stay queued)",
    )
    max_attempts: int = Field(
        2, ge=1, description="runs of a job whose worker died, retry included"
    )
    api_key: SecretStr | None = Field(
        None, description="legacy single key; the same as a one-entry HULLSKEL_API_KEYS"
    )
    api_keys: SecretStr | None = Field(
        None, description="comma-separated bearer tokens for /v1/*; each key is a tenant"
    )
    api_keys_file: Path | None = Field(None, description="one key a line (# comments)")
    metrics_auth: bool = Field(False, description="with keys set, /metrics needs one too")
    auth_fail_limit: int = Field(
        20,
        ge=0,
        description="refused keys from one address within auth_fail_window_s after "
        "which it gets 429 until the window passes (0: off)",
    )
    auth_fail_window_s: float = Field(60.0, gt=0)
    max_queue_per_tenant: int | None = Field(
        None, ge=1, description="queued jobs of one tenant beyond which it gets 429"
    )
    min_free_bytes: int = Field(
        64 * 1024 * 1024,
        ge=0,
        description="free space in data_dir below which jobs are refused (503)",
    )
    sqlite_busy_timeout_s: float = Field(5.0, gt=0, description="SQLite busy_timeout per attempt")
    sqlite_retry_s: float = Field(
        30.0, ge=0, description="total time a statement is retried while the database is busy"
    )
    storage_retry_s: float = Field(
        300.0, ge=0, description="how long a finished job's result waits for storage to come back"
    )
    log_level: str = "info"
    log_json: bool = True
