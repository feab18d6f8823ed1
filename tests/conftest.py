"""Fixtures: database backends (mongomock, the embedded wire-protocol server, and a real
MongoDB when OBJECTWORLD_TEST_MONGODB_URI is set), settings, and an API test client."""

from __future__ import annotations

import logging
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mongomock
import pymongo
import pytest

from service.embedded import EmbeddedMongo
from service.settings import Settings

REAL_URI = os.environ.get("OBJECTWORLD_TEST_MONGODB_URI", "")
BACKENDS = ["mongomock", "wire"] + (["real"] if REAL_URI else [])


@pytest.fixture(autouse=True)
def _root_log_handlers() -> Iterator[None]:
    """A CLI command run in-process points the root logger at the sys.stderr of its test;
    put the handlers back, or later tests log into that closed stream."""
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


@pytest.fixture(scope="session")
def wire_uri(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """URI of one embedded nx-27017 server for the whole session."""
    server = EmbeddedMongo(tmp_path_factory.mktemp("embedded"))
    server.start()
    yield server.uri
    server.stop()


@pytest.fixture(scope="session")
def wire_client(wire_uri: str) -> Iterator[pymongo.MongoClient[dict[str, Any]]]:
    client: pymongo.MongoClient[dict[str, Any]] = pymongo.MongoClient(wire_uri, tz_aware=True)
    yield client
    client.close()


def _fresh_name() -> str:
    return f"t_{uuid.uuid4().hex[:12]}"


@pytest.fixture
def wire_db(wire_client: pymongo.MongoClient[dict[str, Any]]) -> Iterator[Any]:
    """A fresh database on the embedded server (integration tests)."""
    name = _fresh_name()
    yield wire_client[name]
    wire_client.drop_database(name)


@pytest.fixture(params=BACKENDS)
def db(request: pytest.FixtureRequest) -> Iterator[Any]:
    """A fresh database on every backend: store tests run against each."""
    name = _fresh_name()
    if request.param == "mongomock":
        client: Any = mongomock.MongoClient(tz_aware=True)
        yield client[name]
        return
    if request.param == "wire":
        wire: pymongo.MongoClient[dict[str, Any]] = request.getfixturevalue("wire_client")
        yield wire[name]
        wire.drop_database(name)
        return
    real: pymongo.MongoClient[dict[str, Any]] = pymongo.MongoClient(REAL_URI, tz_aware=True)
    yield real[name]
    real.drop_database(name)
    real.close()


@pytest.fixture
def test_settings(tmp_path: Path) -> Settings:
    return Settings(
        environment="test",
        data_dir=tmp_path / "data",
        job_lease_s=5.0,
        heartbeat_interval_s=1.0,
        retry_base_delay_s=0.0,
        max_queue_length=1000,
    )


def collection_counts(db: Any) -> dict[str, int]:
    """Documents per collection (to prove a failed request stored nothing)."""
    return {name: db[name].count_documents({}) for name in db.list_collection_names()}


@pytest.fixture
def api(wire_db, test_settings):
    """The API on a fresh embedded-server database, with one key per role."""
    from tests.helpers.app import make_harness
    from worker.jobs.process_frame import reset_caches

    reset_caches()  # frame ids repeat from test to test; the worker caches are by id
    harness = make_harness(wire_db, test_settings)
    with harness.http:
        yield harness
