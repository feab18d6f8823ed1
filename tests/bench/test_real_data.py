"""The mOSD and kitchen benchmarks end to end on the excerpts in tests/data: frames POSTed
through the HTTP API of a running service, segmented by its worker, read back and scored."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.mosd import format_mosd, run_mosd
from bench.realdata import format_kitchen, run_kitchen

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.mark.slow
def test_mosd_excerpt_each_object_is_one_segment(tmp_path):
    r = run_mosd([DATA / "mosd"], workers=1, baseline=True, explain=True, crops=tmp_path,
                 show_progress=False)  # fmt: skip
    (s,) = r["sets"]
    ours = s["ours"]["all"]
    assert (s["scenes"], ours["objects"], ours["segments"]) == (4, 8, 8)
    assert ours["precision"] == ours["recall"] == 1.0
    assert s["ours"]["le4"] == ours and s["ours"]["gt4"]["objects"] == 0
    assert set(s["against"]) == {"objects", "parts", "whole"}
    assert [row["found"] for row in s["per_scene"]] == [2, 2, 2, 2]
    assert s["baseline"]["all"]["objects"] == 8  # scored on the same objects
    assert sum(s["causes"].values()) == 0 and s["explained_differently"] == []
    assert not list(tmp_path.iterdir())  # nothing missed, no crop
    text = format_mosd(r, verbose=True)
    assert "1.000 / 1.000" in text and "naive Open3D" in text


@pytest.mark.slow
def test_kitchen_excerpt_table_is_one_plane_and_objects_stay_put():
    """The first 12 real frames: the table (-0.77 m) is one plane, the mug and the
    magazines are instances seen several times, none with sightings 10 cm apart."""
    r = run_kitchen(DATA / "kitchen", workers=1, show_progress=False)
    assert r["frames"] == 12 and r["failed_jobs"] == 0
    tables = [p for p in r["planes"] if not p["is_floor"] and abs(p["height"] + 0.77) < 0.02]
    assert len(tables) == 1 and tables[0]["area"] > 0.5
    assert r["multi_sighting_instances"] >= 2
    assert r["instances_spread_over_limit"] == r["instances_spread_beyond_width"] == 0
    assert all(row["width_m"] > 0 for row in r["instances"])
    assert all(row["centroid_spread_m"] >= 0 for row in r["instances"])
    assert "with the segments' centroids" in format_kitchen(r)
    assert "sightings > 10 cm apart: 0" in format_kitchen(r)
