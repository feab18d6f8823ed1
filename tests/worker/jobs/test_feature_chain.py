"""Placing frames aligned through another (``worker.jobs.feature_map._chained``): the
cached ICP between a placing frame B and an aligned placing frame A, then A's correction
into the new frame. An object's clusters come from the few frames that first saw it;
without this they were never aligned, never seen through, and the object never went."""

from __future__ import annotations

from typing import Any

import numpy as np

from service.store import Store
from service.store.icp_cache import entry
from worker.jobs.associate import FrameClouds
from worker.jobs.feature_map import _chained, _Table
from worker.registration import IcpParams


def _shift(x: float, y: float, z: float = 0.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = [x, y, z]
    return m


def test_a_placing_frame_is_aligned_through_the_cached_icp_with_an_aligned_one(
    wire_db: Any,
) -> None:
    store = Store(wire_db)  # (mongomock lacks the bulk upserts the cache writes with)
    clouds = FrameClouds(IcpParams())
    key = clouds.params.key()
    table = _Table()
    a, b, c, d, e = (table.key(f) for f in ("fa", "fb", "fc", "fd", "fe"))
    store.icp_cache.put_many([
        # b onto a: b's points move 5 cm in y onto a's
        entry("fb", "fa", key, transform=_shift(0, 0.05).reshape(-1).tolist(), fitness=0.9,
              rmse=0.01, accepted=True, seconds=0.01),
        # a onto c, the other way round: c's points onto a's are the inverse
        entry("fa", "fc", key, transform=_shift(0, 0.02).reshape(-1).tolist(), fitness=0.9,
              rmse=0.01, accepted=True, seconds=0.01),
        # d's ICP with a was not accepted
        entry("fd", "fa", key, transform=_shift(0.3, 0).reshape(-1).tolist(), fitness=0.1,
              rmse=0.05, accepted=False, seconds=0.01),
    ])  # fmt: skip
    to_here = {a: _shift(0.1, 0)}  # a's points into the new frame
    got = _chained(store, table, np.array([b, c, d, e]), to_here, clouds)
    assert sorted(got) == [b, c]  # d: not accepted; e: no pair cached
    np.testing.assert_allclose(got[b], _shift(0.1, 0.05))
    np.testing.assert_allclose(got[c], _shift(0.1, -0.02))
    assert _chained(store, table, np.array([b]), {}, clouds) == {}
