"""Settings from env, TOML and overrides; placeholder secrets refused outside development."""

from __future__ import annotations

import pytest

from service.errors import ConfigError
from service.settings import load_settings


@pytest.fixture(autouse=True)
def clean_env(monkeypatch):
    for name in (
        "OBJECTWORLD_CONFIG",
        "OBJECTWORLD_ADMIN_KEY",
        "OBJECTWORLD_ENVIRONMENT",
        "OBJECTWORLD_WORKERS",
        "OBJECTWORLD_MONGODB_URI",
        "OBJECTWORLD_PORT",
    ):
        monkeypatch.delenv(name, raising=False)


def test_defaults_are_embedded_development():
    s = load_settings()
    assert s.embedded and s.environment == "development" and s.port == 8000
    assert s.max_body_bytes == 16 * 1024 * 1024


def test_env_beats_toml_beats_defaults(tmp_path, monkeypatch):
    config = tmp_path / "ow.toml"
    config.write_text('workers = 4\nport = 9000\nmongodb_uri = "mongodb://db:27017"\n')
    monkeypatch.setenv("OBJECTWORLD_WORKERS", "3")
    s = load_settings(config)
    assert s.workers == 3 and s.port == 9000 and not s.embedded
    assert load_settings(config, port=9100).port == 9100


def test_missing_config_file_is_an_error(tmp_path):
    with pytest.raises(ConfigError):
        load_settings(tmp_path / "nope.toml")


@pytest.mark.parametrize("key", ["changeme", "admin", "short"])
def test_placeholder_admin_key_refused_in_production(monkeypatch, key):
    monkeypatch.setenv("OBJECTWORLD_ENVIRONMENT", "production")
    monkeypatch.setenv("OBJECTWORLD_ADMIN_KEY", key)
    with pytest.raises(ConfigError) as err:
        load_settings()
    assert err.value.field == "admin_key"


def test_production_requires_an_admin_key(monkeypatch):
    monkeypatch.setenv("OBJECTWORLD_ENVIRONMENT", "production")
    with pytest.raises(ConfigError):
        load_settings()
    monkeypatch.setenv("OBJECTWORLD_ADMIN_KEY", "a-long-and-random-admin-secret")
    assert load_settings().admin_key.get_secret_value().startswith("a-long")


def test_development_accepts_placeholders(monkeypatch):
    monkeypatch.setenv("OBJECTWORLD_ADMIN_KEY", "changeme")
    assert load_settings().admin_key is not None


def test_heartbeat_must_be_shorter_than_lease():
    with pytest.raises(ValueError):
        load_settings(job_lease_s=5.0, heartbeat_interval_s=10.0)
