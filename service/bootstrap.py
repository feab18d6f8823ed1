"""Start-up steps shared by ``objectworld up``, the API and the CLI."""

from __future__ import annotations

import logging
from typing import Any

from pymongo.database import Database

from migrations.runner import apply_all
from models.keys import Role
from service.settings import Settings
from service.store.keys import ApiKeyRepository

log = logging.getLogger(__name__)

BOOTSTRAP_KEY_ID = "k_bootstrap_admin"


def prepare_database(db: Database[dict[str, Any]], settings: Settings) -> list[str]:
    """Apply pending migrations and register the bootstrap admin key; returns applied ids."""
    applied = apply_all(db)
    if settings.admin_key is not None and settings.admin_key.get_secret_value():
        ApiKeyRepository(db).ensure(
            settings.admin_key.get_secret_value(),
            Role.ADMIN,
            name="bootstrap (OBJECTWORLD_ADMIN_KEY)",
            key_id=BOOTSTRAP_KEY_ID,
        )
    return applied
