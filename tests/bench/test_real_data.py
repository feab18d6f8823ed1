"""The mOSD benchmark end to end on the four excerpt scenes in tests/data: frames POSTed
through the HTTP API of a running service, segmented by its worker, read back and scored."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.realdata import format_mosd, run_mosd

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.mark.slow
def test_mosd_excerpt_each_object_is_one_segment():
    r = run_mosd(DATA / "mosd", workers=1, show_progress=False)
    assert (r["scenes"], r["objects"], r["segments"]) == (4, 8, 8)
    assert r["precision"] == r["recall"] == 1.0
    assert set(r["against"]) == {"objects", "parts", "whole"}
    assert [row["found"] for row in r["per_scene"]] == [2, 2, 2, 2]
    assert "precision 1.000" in format_mosd(r, verbose=True)
