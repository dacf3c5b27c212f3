"""Service settings: environment (``HULLSKEL_*``) first, CLI flags override."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Everything the service reads from its environment; ``Settings(**flags)`` overrides."""

    model_config = SettingsConfigDict(env_prefix="HULLSKEL_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Path("hullskel-data")
    workers: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1, le=256)
    executor: Literal["process", "thread", "dask"] = "process"
    dask_address: str | None = Field(None, description="Dask scheduler (tcp://host:8786) for executor=dask")
    job_fn: str = "worker.pipeline:run_job"
    warm_up: bool = True
    max_queue: int = Field(256, ge=1, description="queued jobs beyond which POST /v1/jobs answers 429")
    max_body_bytes: int = Field(64 * 1024 * 1024, ge=1024)
    max_wait_s: float = 30.0
    max_attempts: int = Field(2, ge=1, description="runs of a job whose worker died, retry included")
    api_key: str | None = None
    log_level: str = "info"
    log_json: bool = True
