"""Repositories: the only code that talks to pymongo. One module per aggregate."""

from __future__ import annotations

from typing import Any

from pymongo.database import Database

from service.store.blobs import BlobStore
from service.store.counters import CounterRepository
from service.store.frames import FrameRepository
from service.store.keys import ApiKeyRepository
from service.store.registry import RegistryRepository
from service.store.stats import StatsRepository


class Store:
    """All repositories over one database; build one per process after any fork."""

    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self.db = db
        self.blobs = BlobStore(db)
        self.counters = CounterRepository(db)
        self.frames = FrameRepository(db)
        self.keys = ApiKeyRepository(db)
        self.registry = RegistryRepository(db)
        self.stats = StatsRepository(db)

    def ping(self) -> None:
        """Raise if the database does not answer."""
        self.db.client.admin.command("ping")
