"""The repositories under test, on every backend (mongomock, the embedded server, a real
MongoDB if configured): a migrated database per test."""

from __future__ import annotations

import pytest

from migrations.runner import apply_all
from service.store import Store


@pytest.fixture
def store(db):
    apply_all(db)
    return Store(db)
