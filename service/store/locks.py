"""Named leases in MongoDB: one holder at a time, expiring if the holder dies."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

from pymongo.database import Database
from pymongo.errors import DuplicateKeyError

from service.errors import ServiceError
from service.store.util import ts, utcnow

POLL_S = 0.02


class LockTimeout(ServiceError):
    """The lock stayed taken longer than the caller would wait (retry the job later)."""

    code = "lock_timeout"


class LockRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["locks"]

    def try_acquire(self, name: str, owner: str, ttl_s: float) -> bool:
        now = ts(utcnow())
        taken = self._col.find_one_and_update(
            {"_id": name, "$or": [{"owner": None}, {"expires_at": {"$lt": now}}, {"owner": owner}]},
            {"$set": {"owner": owner, "expires_at": now + ttl_s}},
        )
        if taken is not None:
            return True
        try:  # first use of this lock
            self._col.insert_one({"_id": name, "owner": owner, "expires_at": now + ttl_s})
            return True
        except DuplicateKeyError:
            return False

    def release(self, name: str, owner: str) -> None:
        self._col.update_one({"_id": name, "owner": owner}, {"$set": {"owner": None}})

    @contextlib.contextmanager
    def hold(
        self, name: str, owner: str, *, ttl_s: float = 60.0, wait_s: float = 120.0
    ) -> Iterator[None]:
        """Hold ``name`` for the block; raises LockTimeout after ``wait_s``."""
        deadline = time.monotonic() + wait_s
        while not self.try_acquire(name, owner, ttl_s):
            if time.monotonic() > deadline:
                raise LockTimeout(f"lock {name} held by another worker for over {wait_s} s")
            time.sleep(POLL_S)
        try:
            yield
        finally:
            self.release(name, owner)
