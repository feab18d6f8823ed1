"""The place test behind the changes query and the feature map's appearances
(``models.depth_grid.saw_empty``) on a constructed view: a camera at the origin looking
along +z, a 30 x 40 depth grid."""

from __future__ import annotations

import numpy as np

from models.depth_grid import saw_empty

INTRINSICS = {"fx": 525.0, "fy": 525.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}
POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}  # fmt: skip
PLACE = {"x": 0.0, "y": 0.0, "z": 2.0}  # the image centre: grid cell (15, 20)


def view(grid: np.ndarray) -> dict:
    return {"pose": POSE, "intrinsics": INTRINSICS, "depth_grid": grid}


def test_a_place_is_seen_empty_where_the_depth_lies_beyond_it():
    wall = np.full((30, 40), 3000, np.uint16)  # mm
    assert saw_empty(view(wall), PLACE)
    front = wall.copy()
    front[15, 20] = 1950  # the object's front, nearer than its centre: still there
    assert not saw_empty(view(front), PLACE)
    close = wall.copy()
    close[15, 20] = 2010  # 1 cm beyond: within EMPTY_BEYOND_M
    assert not saw_empty(view(close), PLACE)
    blind = wall.copy()
    blind[15, 20] = 0  # no reading: not seen
    assert not saw_empty(view(blind), PLACE)
    assert not saw_empty(view(wall), {"x": 0.0, "y": 0.0, "z": -2.0})  # behind the camera
    assert not saw_empty(view(wall), {"x": 3.0, "y": 0.0, "z": 2.0})  # outside the image


def test_appeared_needs_the_readings_around_the_place_beyond_it_too():
    """Something nearer two cells from the place (32 px) leaves the place's own cell empty
    but not its surroundings (where a mislocalised object may stand); cells without a
    reading do not count."""
    grid = np.full((30, 40), 3000, np.uint16)
    grid[15, 22] = 1500
    grid[14, 19] = 0
    assert saw_empty(view(grid), PLACE)
    assert saw_empty(view(grid), PLACE, around_cells=1)
    assert not saw_empty(view(grid), PLACE, around_cells=2)
    grid[15, 22] = 0
    assert saw_empty(view(grid), PLACE, around_cells=2)


def test_many_points_at_once_agree_with_one_at_a_time() -> None:
    from models.depth_grid import saw_empty_many

    rng = np.random.default_rng(4)
    grid = rng.integers(1500, 2600, size=(30, 40)).astype(np.uint16)
    grid[rng.random((30, 40)) < 0.1] = 0
    points = np.column_stack([rng.uniform(-1.2, 1.2, 300), rng.uniform(-0.9, 0.9, 300),
                              rng.uniform(-0.5, 3.0, 300)])  # fmt: skip
    for k in (0, 1, 2):
        many = saw_empty_many(view(grid), points, around_cells=k)
        one = [saw_empty(view(grid), dict(zip("xyz", p, strict=True)), around_cells=k)
               for p in points]  # fmt: skip
        assert many.tolist() == one
        assert 0 < many.sum() < len(points)


def test_many_views_at_once_agree_with_one_at_a_time() -> None:
    """``saw_empty_views`` gives each view's ``saw_empty_many``: views at other poses and
    with other intrinsics, one without a grid, and one with a grid of another shape."""
    from models.depth_grid import saw_empty_many, saw_empty_views

    rng = np.random.default_rng(5)
    points = np.column_stack([rng.uniform(-1.2, 1.2, 200), rng.uniform(-0.9, 0.9, 200),
                              rng.uniform(-0.5, 3.0, 200)])  # fmt: skip
    views = []
    for n in range(6):
        shape = (15, 20) if n == 4 else (30, 40)
        grid = rng.integers(1500, 2600, size=shape).astype(np.uint16)
        grid[rng.random(shape) < 0.1] = 0
        v = view(None if n == 3 else grid)
        v["pose"] = {"position": dict(zip("xyz", rng.normal(0, 0.05, 3), strict=True)),
                     "orientation": {"x": 0.0, "y": 0.0, "z": float(rng.normal(0, 0.05)),
                                     "w": 1.0}}  # fmt: skip
        q = v["pose"]["orientation"]
        norm = float(np.sqrt(q["z"] ** 2 + 1.0))
        q["z"], q["w"] = q["z"] / norm, 1.0 / norm
        if n == 5:
            v["intrinsics"] = {**v["intrinsics"], "fx": 400.0, "fy": 400.0}
        views.append(v)
    for k in (0, 2):
        together = saw_empty_views(views, points, around_cells=k)
        apart = np.stack([saw_empty_many(v, points, around_cells=k) for v in views])
        assert together.tolist() == apart.tolist()
        assert 0 < together.sum() < together.size
    assert saw_empty_views([], points).shape == (0, 200)


def test_in_sight_is_inside_the_image_in_range_and_not_behind_something_nearer():
    from models.depth_grid import HIDDEN_NEARER_M, in_sight

    table = np.full((30, 40), 2000, np.uint16)  # the place's own depth: occupied or not
    assert in_sight(view(table), PLACE) and not saw_empty(view(table), PLACE)
    hidden = table.copy()
    hidden[15, 20] = round((2.0 - HIDDEN_NEARER_M - 0.05) * 1000)  # something well in front
    assert not in_sight(view(hidden), PLACE)
    blind = table.copy()
    blind[15, 20] = 0
    assert not in_sight(view(blind), PLACE)
    assert not in_sight(view(table), {"x": 3.0, "y": 0.0, "z": 2.0})  # outside the image
    assert not in_sight(view(table), {"x": 0.0, "y": 0.0, "z": 4.0})  # beyond range
    assert in_sight({"pose": POSE, "intrinsics": INTRINSICS}, PLACE)  # no grid: frustum only
