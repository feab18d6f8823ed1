"""Discover, apply and report migrations."""

from __future__ import annotations

import importlib.util
import logging
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymongo import IndexModel
from pymongo.database import Database

from models.clock import ts, utcnow

log = logging.getLogger(__name__)

MIGRATIONS_DIR = Path(__file__).resolve().parent
NAME_PATTERN = re.compile(r"^(\d{4})_[a-z0-9_]+\.py$")


@dataclass(frozen=True)
class Migration:
    id: str  # file stem, e.g. "0001_initial"
    description: str
    up: Callable[[Database[dict[str, Any]]], None]
    indexes: dict[str, list[IndexModel]]


def discover(directory: Path = MIGRATIONS_DIR) -> list[Migration]:
    """All migrations in file-name order."""
    found = []
    for path in sorted(directory.iterdir()):
        if not NAME_PATTERN.match(path.name):
            continue
        spec = importlib.util.spec_from_file_location(f"migrations._m{path.stem}", path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        found.append(
            Migration(
                id=path.stem,
                description=getattr(module, "DESCRIPTION", ""),
                up=module.up,
                indexes=getattr(module, "INDEXES", {}),
            )
        )
    return found


def applied_ids(db: Database[dict[str, Any]]) -> set[str]:
    return {doc["_id"] for doc in db["migrations"].find({}, {"_id": 1})}


def pending(db: Database[dict[str, Any]]) -> list[Migration]:
    done = applied_ids(db)
    return [m for m in discover() if m.id not in done]


def apply_all(db: Database[dict[str, Any]]) -> list[str]:
    """Apply pending migrations in order; safe to run concurrently (every step idempotent)."""
    applied = []
    for migration in pending(db):
        log.info(
            "applying migration %s: %s",
            migration.id,
            migration.description,
            extra={"action": "migrate", "migration": migration.id},
        )
        migration.up(db)
        db["migrations"].update_one(
            {"_id": migration.id},
            {"$setOnInsert": {"applied_at": ts(utcnow()), "description": migration.description}},
            upsert=True,
        )
        applied.append(migration.id)
    return applied


def create_indexes(db: Database[dict[str, Any]], indexes: dict[str, list[IndexModel]]) -> None:
    """Create declared indexes (idempotent: create_index on an existing index is a no-op)."""
    for collection, models in indexes.items():
        if models:
            db[collection].create_indexes(models)


def index_keys(db: Database[dict[str, Any]], collection: str) -> set[tuple[str, ...]]:
    """Field tuples of a collection's indexes, ignoring names and directions (nx-27017 reports
    its own names and drops directions, so names cannot be compared across servers)."""
    info = db[collection].index_information()
    return {tuple(field for field, _ in spec["key"]) for spec in info.values()}


def declared_index_keys(migrations: Iterable[Migration]) -> dict[str, set[tuple[str, ...]]]:
    declared: dict[str, set[tuple[str, ...]]] = {}
    for migration in migrations:
        for collection, models in migration.indexes.items():
            for model in models:
                declared.setdefault(collection, set()).add(tuple(model.document["key"].keys()))
    return declared
