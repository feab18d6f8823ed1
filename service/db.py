"""MongoDB connection: one client per process, real MongoDB or the embedded server."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pymongo
from pymongo.database import Database
from pymongo.errors import PyMongoError

from service.embedded import EmbeddedMongo, discover
from service.errors import DatabaseUnavailable
from service.settings import Settings

log = logging.getLogger(__name__)

SERVER_SELECTION_TIMEOUT_MS = 5000


def connect(uri: str, *, appname: str = "objectworld") -> pymongo.MongoClient[dict[str, Any]]:
    """A client that returns aware UTC datetimes; checks the server answers."""
    client: pymongo.MongoClient[dict[str, Any]] = pymongo.MongoClient(
        uri,
        tz_aware=True,
        appname=appname,
        serverSelectionTimeoutMS=SERVER_SELECTION_TIMEOUT_MS,
    )
    try:
        client.admin.command("ping")
    except PyMongoError as exc:
        client.close()
        raise DatabaseUnavailable(f"cannot reach MongoDB at {redact(uri)}: {exc}") from exc
    return client


def redact(uri: str) -> str:
    """The URI without its password, for logs and errors."""
    if "@" not in uri or "://" not in uri:
        return uri
    scheme, rest = uri.split("://", 1)
    creds, host = rest.rsplit("@", 1)
    user = creds.split(":", 1)[0]
    return f"{scheme}://{user}:***@{host}"


@dataclass
class Connection:
    """An open database plus how it was reached (``embedded`` owns a server if it started one)."""

    client: pymongo.MongoClient[dict[str, Any]]
    db: Database[dict[str, Any]]
    uri: str
    embedded: EmbeddedMongo | None = None


@contextlib.contextmanager
def open_database(settings: Settings, *, appname: str = "objectworld") -> Iterator[Connection]:
    """Connect per ``settings``; with no URI reuse the data dir's running embedded server or
    start one for the duration of the block."""
    server: EmbeddedMongo | None = None
    uri = settings.mongodb_uri
    if not uri:
        uri = discover(settings.data_dir) or ""
        if not uri:
            server = EmbeddedMongo(settings.data_dir)
            uri = server.start()
    try:
        client = connect(uri, appname=appname)
        try:
            yield Connection(client, client[settings.database], uri, server)
        finally:
            client.close()
    finally:
        if server is not None:
            server.stop()
