"""The world model does not depend on how many workers built it (issue 23): the same frames,
posted through the API, processed by 1, 2 or 4 worker processes on the embedded database,
give the same segments, instances and classes, up to the numbering of their ids."""

from __future__ import annotations

import os

import pytest

from sim.robot import Upload, render_uploads
from sim.world import load_world
from tests.helpers.world_model import build, world_model


@pytest.fixture(scope="module")
def tiny() -> list[Upload]:
    return list(render_uploads(load_world("tiny")))


@pytest.fixture(scope="module")
def office() -> list[Upload]:
    """The first 16 frames of the office patrol: two tables, a shelf, a few objects each."""
    return list(render_uploads(load_world("office"), limit=16))


@pytest.mark.parametrize(("world", "counts"), [("tiny", (1, 2, 4)), ("office", (1, 2, 4))])
def test_any_number_of_workers_builds_the_same_world_model(
    request, wire_uri, wire_client, world, counts
):
    uploads = request.getfixturevalue(world)
    models = []
    for n in counts:
        db = wire_client[f"t_workers_{world}_{n}_{os.getpid()}"]
        wire_client.drop_database(db.name)
        try:
            build(wire_uri, db, uploads, workers=n, jobs=1 if n < 4 else 2)
            models.append(world_model(db))
        finally:
            wire_client.drop_database(db.name)
    assert len(models[0]["instances"]) > 2 and len(models[0]["classes"]) > 1
    for n, model in zip(counts[1:], models[1:], strict=True):
        assert model == models[0], f"{n} workers built another world model than one"
