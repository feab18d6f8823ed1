"""Named leases in MongoDB: one holder at a time, expiring if the holder dies.

Threads of one process (a worker's job slots) first queue on a lock of the process for
the same name, so only one of them polls the database for the lease and the others wait
without sending a command (two slots polling every 20 ms sent ~100 commands a second)."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from typing import Any

from pymongo.database import Database
from pymongo.errors import DuplicateKeyError

from models.clock import ts, utcnow
from service.errors import ServiceError

POLL_S = 0.02

_local_guard = threading.Lock()
_local: dict[str, threading.RLock] = {}


def _process_lock(name: str) -> threading.RLock:
    """The lock of this process for ``name`` (re-entrant: a thread holding the lease may
    ask again, as ``try_acquire`` allows its owner)."""
    with _local_guard:
        return _local.setdefault(name, threading.RLock())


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
        local = _process_lock(name)
        if not local.acquire(timeout=wait_s):
            raise LockTimeout(f"lock {name} held by another job for over {wait_s} s")
        try:
            while not self.try_acquire(name, owner, ttl_s):
                if time.monotonic() > deadline:
                    raise LockTimeout(f"lock {name} held by another worker for over {wait_s} s")
                time.sleep(POLL_S)
            try:
                yield
            finally:
                self.release(name, owner)
        finally:
            local.release()
