"""The feature-map stage's cells: clusters split by cell and read back give the same
clusters, frame references and all; the cells read for a frame hold every place a new
cluster of it can land in."""

from __future__ import annotations

import numpy as np

from service.store.features import cells_of
from worker.feature_map import FeatureClusters, FeatureMapParams, Features, update_map
from worker.jobs.feature_map import _cells_in_view, _decode, _encode, _Table


def _clusters() -> tuple[FeatureClusters, _Table]:
    p = FeatureMapParams()
    table = _Table()
    pts = np.array([[0.5, 0.5, 0.8], [1.5, 0.2, 0.9], [-0.5, 2.5, 0.7]])
    feats = Features(pts, np.arange(96, dtype=np.uint8).reshape(3, 32), np.zeros((3, 2)))
    ids = iter(range(10, 100))
    first = update_map(FeatureClusters.empty(p), feats, np.zeros(0, np.int8), table.key("f-a"),
                       5.0, lambda n: np.array([next(ids) for _ in range(n)]), p)  # fmt: skip
    c = first.clusters
    c.frames[1, 1] = table.key("f-b")
    return c, table


def test_clusters_split_by_cell_read_back_the_same() -> None:
    clusters, table = _clusters()
    cells = _encode(clusters, cells_of(clusters.points), table, {(7, 7)})
    assert sorted(c.cell for c in cells) == [(-1, 2), (0, 0), (1, 0), (7, 7)]
    assert [c.size for c in sorted(cells, key=lambda c: c.cell)] == [1, 1, 1, 0]
    again = _Table()
    back = _decode(cells, again, FeatureMapParams())
    order = np.argsort(back.ids)
    for name in ("ids", "points", "descriptors", "n_descriptors", "seen", "missed", "state",
                 "updated", "state_at"):  # fmt: skip
        np.testing.assert_array_equal(getattr(back, name)[order], getattr(clusters, name))
    frames = [[again.ids[k] if k >= 0 else None for k in row] for row in back.frames[order]]
    assert frames[1][:2] == ["f-a", "f-b"] and frames[0][:2] == ["f-a", None]
    assert [again.ids[k] for k in back.anchor[order]] == ["f-a"] * 3


def test_the_cells_read_cover_the_camera_what_it_sees_and_its_features() -> None:
    pose = np.eye(4)
    pose[:3, 3] = [0.2, 0.3, 1.2]
    seen = np.array([[2.4, 0.1, 0.8]])
    feature = np.array([[0.5, -1.2, 0.8]])  # outside the box of the sampled points
    cells = set(_cells_in_view(pose, seen, feature))
    assert {(0, 0), (2, 0), (0, -2), (2, -2)} <= cells
    assert len(cells) == 9
