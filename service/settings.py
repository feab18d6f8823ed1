"""Service settings from ``OBJECTWORLD_*`` environment variables and an optional TOML file."""

from __future__ import annotations

import os
from contextvars import ContextVar
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from models.images import MAX_IMAGE_PIXELS
from service.errors import ConfigError

#: Secrets that must never protect a deployment outside development.
PLACEHOLDER_SECRETS = frozenset({"changeme", "change-me", "admin", "secret", "password", "test"})
MIN_SECRET_LENGTH = 16
CONFIG_ENV = "OBJECTWORLD_CONFIG"
#: The TOML file passed to load_settings (takes the place of OBJECTWORLD_CONFIG).
_config_file: ContextVar[str | None] = ContextVar("objectworld_config_file", default=None)


class Settings(BaseSettings):
    """Everything configurable; see README "Configuration" for the variable names."""

    model_config = SettingsConfigDict(env_prefix="OBJECTWORLD_", extra="ignore")

    environment: Literal["development", "test", "production"] = "development"
    mongodb_uri: str = Field(default="", description="empty: start the embedded database")
    database: str = "objectworld"
    data_dir: Path = Path("objectworld-data")
    #: where blobs (images, ICP clouds) are written as files, shared by every process of
    #: the service; ``up`` with the embedded database sets it to ``<data_dir>/blobs``.
    #: Unset: blobs are documents and GridFS in the database (several machines)
    blob_dir: Path | None = None
    #: where CLI commands find the service (default: this host at ``port``)
    url: str | None = None
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    admin_key: SecretStr | None = None
    #: when set, GET /metrics needs "Authorization: Bearer <this>" (Prometheus'
    #: bearer_token); unset, /metrics is open, as /healthz
    metrics_key: SecretStr | None = None

    workers: int = Field(default=2, ge=0, le=64)
    #: native threads (BLAS, OpenMP, OpenCV) of each worker: one core per worker
    worker_threads: int = Field(default=1, ge=1, le=256)
    #: jobs each worker runs at a time, one thread each (worker/main.py): one computes
    #: while another waits for the database
    worker_jobs: int = Field(default=1, ge=1, le=16)
    max_body_bytes: int = Field(default=16 * 1024 * 1024, ge=1024)
    #: images with more pixels are refused from their header, before decoding (bombs)
    max_image_pixels: int = Field(default=MAX_IMAGE_PIXELS, ge=1)
    #: frames decoded at a time by one API process (the rest wait): bounds its memory
    max_decodes: int = Field(default=2, ge=1, le=64)
    max_queue_length: int = Field(default=1000, ge=1)
    queue_retry_after_s: int = Field(default=2, ge=1)

    job_lease_s: float = Field(default=30.0, gt=0)
    heartbeat_interval_s: float = Field(default=10.0, gt=0)
    job_max_attempts: int = Field(default=5, ge=1)
    #: the raw images of a frame skipped near a keyframe are dropped this long after it
    #: arrived (the ``compact`` job); its meta, pose and keyframe decision stay; 0: they
    #: are never written
    skipped_images_ttl_s: float = Field(default=3600.0, ge=0)
    #: days a processed frame keeps its raw images (the ``compact`` job drops them after;
    #: crops, point clouds, ICP clouds and descriptors stay, so every query answers as
    #: before); unset: forever
    processed_images_keep_days: float | None = Field(default=None, gt=0)
    #: how often the scheduler queues the ``compact`` job (0: never)
    compact_interval_s: float = Field(default=300.0, ge=0)
    retry_base_delay_s: float = Field(default=2.0, ge=0)
    retry_max_delay_s: float = Field(default=300.0, ge=0)
    poll_interval_s: float = Field(default=0.2, gt=0)
    shutdown_grace_s: float = Field(default=30.0, ge=0)

    log_level: str = "INFO"
    log_format: Literal["text", "json"] = "text"

    @model_validator(mode="after")
    def _consistent(self) -> Settings:
        if self.heartbeat_interval_s >= self.job_lease_s:
            raise ValueError("heartbeat_interval_s must be shorter than job_lease_s")
        return self

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        config = _config_file.get() or os.environ.get(CONFIG_ENV)
        if config:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=Path(config)))
        return tuple(sources)

    @property
    def embedded(self) -> bool:
        return not self.mongodb_uri

    @property
    def blob_files_dir(self) -> Path | None:
        """Where this process reads and writes blob files: ``blob_dir``, or with the
        embedded database the data dir's ``blobs/`` (as ``up`` tells its children)."""
        if self.blob_dir is not None:
            return self.blob_dir
        return self.data_dir / "blobs" if self.embedded else None


def load_settings(config_file: Path | None = None, **overrides: object) -> Settings:
    """Build settings at start-up (never at import): env > TOML file > defaults.

    Refuses a placeholder admin key outside development.
    """
    if config_file is not None and not config_file.is_file():
        raise ConfigError(f"config file {config_file} does not exist", field="config")
    if config_file is None and (path := os.environ.get(CONFIG_ENV)) and not Path(path).is_file():
        raise ConfigError(f"{CONFIG_ENV}={path} does not exist", field="config")
    token = _config_file.set(str(config_file) if config_file is not None else None)
    try:
        settings = Settings(**overrides)  # type: ignore[arg-type]
    finally:
        _config_file.reset(token)
    check_secrets(settings)
    return settings


def check_secrets(settings: Settings) -> None:
    """Outside development an admin key must be set, long and not a placeholder."""
    if settings.environment == "development":
        return
    key = settings.admin_key.get_secret_value() if settings.admin_key else ""
    if settings.environment == "production" and not key:
        raise ConfigError("OBJECTWORLD_ADMIN_KEY must be set in production", field="admin_key")
    if key and (key.lower() in PLACEHOLDER_SECRETS or len(key) < MIN_SECRET_LENGTH):
        raise ConfigError(
            f"OBJECTWORLD_ADMIN_KEY is a placeholder or shorter than {MIN_SECRET_LENGTH} "
            f"characters; refusing to start in {settings.environment}",
            field="admin_key",
        )
