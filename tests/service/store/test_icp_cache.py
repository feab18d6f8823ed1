"""The ICP result cache."""

from __future__ import annotations

import numpy as np
import pymongo
import pytest


def test_icp_cache_reads_and_writes_many_pairs_at_once_and_the_first_writer_wins(store, db):
    from service.store.icp_cache import entry

    if not isinstance(db, pymongo.database.Database):
        pytest.skip("mongomock's bulk_write does not take this pymongo's UpdateOne")
    eye = np.eye(4).reshape(-1).tolist()
    shifted = np.eye(4)
    shifted[0, 3] = 0.02
    made = [
        entry("f3", "f1", "p", transform=shifted.reshape(-1).tolist(), fitness=0.9,
              rmse=0.004, accepted=True, seconds=0.01),
        entry("f3", "f2", "p", transform=eye, fitness=0.1, rmse=0.02, accepted=False,
              seconds=0.01),
    ]  # fmt: skip
    store.icp_cache.put_many(made)
    store.icp_cache.put_many([])  # nothing to write is not an error
    # a second writer of the same pair changes nothing
    store.icp_cache.put_many([{**made[0], "fitness": 0.5}])
    got = store.icp_cache.get_many("f3", ["f1", "f2", "f9"], "p")
    assert sorted(got) == ["f1", "f2"]
    assert got["f1"].fitness == 0.9 and got["f1"].accepted is True
    assert got["f1"].transform[3] == pytest.approx(0.02)
    assert got["f2"].accepted is False
    # the pair is unordered, the parameters are not
    assert store.icp_cache.get("f1", "f3", "p").source == "f3"
    assert store.icp_cache.get_many("f3", ["f1"], "q") == {}
    assert store.icp_cache.get_many("f3", [], "p") == {}
    assert store.icp_cache.count() == 2
