from __future__ import annotations

import pytest

from tests.helpers.app import make_harness


@pytest.fixture
def api(wire_db, test_settings):
    """The API on a fresh embedded-server database, with one key per role."""
    harness = make_harness(wire_db, test_settings)
    with harness.http:
        yield harness
