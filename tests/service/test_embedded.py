"""The embedded nx-27017 server: start, reuse of data across restarts, one owner per dir."""

from __future__ import annotations

import pymongo
import pytest

from service.db import open_database
from service.embedded import EmbeddedMongo, discover, ping
from service.errors import DatabaseUnavailable
from service.settings import Settings


def test_data_survives_restart_and_discovery(tmp_path):
    server = EmbeddedMongo(tmp_path)
    uri = server.start()
    assert ping(uri) and discover(tmp_path) == uri
    with pytest.raises(DatabaseUnavailable):
        EmbeddedMongo(tmp_path).start()  # the data dir is owned
    client = pymongo.MongoClient(uri)
    client.ow.things.insert_one({"_id": 1, "v": "kept"})
    client.close()
    server.stop()
    assert not ping(uri, timeout_ms=200) and discover(tmp_path) is None

    again = EmbeddedMongo(tmp_path)
    uri2 = again.start()
    try:
        client = pymongo.MongoClient(uri2)
        assert client.ow.things.find_one({"_id": 1}) == {"_id": 1, "v": "kept"}
        client.close()
    finally:
        again.stop()


def test_open_database_reuses_a_running_server(tmp_path):
    settings = Settings(data_dir=tmp_path)
    with EmbeddedMongo(tmp_path) as server:
        with open_database(settings) as conn:
            assert conn.uri == server.uri and conn.embedded is None
    with open_database(settings) as conn:  # none running: starts and owns one
        assert conn.embedded is not None
        uri = conn.uri
    assert not ping(uri, timeout_ms=200)
