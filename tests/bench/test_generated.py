"""``bench discovery --generated``: a row a world, their minimum and mean (the discovery
run itself replaced by constructed results: it is the figures' bookkeeping under test)."""

from __future__ import annotations

import bench.generated as generated


def _result(p: float, classwise: float) -> dict:
    return {
        "segmentation": {"precision": p, "recall": 0.9},
        "association": {"classwise_precision": classwise, "intra_instance_recall": 1.0,
                        "inter_instance_recall": 0.8},
        "changes": {"object_changed_precision": 0.5, "object_changed_recall": 0.25,
                    "object_changed_recall_observable": 0.5},
        "counts": {"found_classes": 3, "true_classes": 2, "found_instances": 4,
                   "true_instances": 4},
    }  # fmt: skip


def test_each_world_then_min_and_mean(monkeypatch):
    worlds = []

    def fake_run(path, **kwargs):
        worlds.append(open(path).read())
        return _result(0.9 + 0.05 * (len(worlds) - 1), 1.0 - 0.5 * (len(worlds) - 1))

    monkeypatch.setattr(generated, "run", fake_run)
    r = generated.run_generated(2, 7, show_progress=False)
    assert [w["seed"] for w in r["worlds"]] == [7, 8]
    assert 'name = "generated-7"' in worlds[0] and 'name = "generated-8"' in worlds[1]
    assert r["min"]["classwise P"] == 0.5 and r["mean"]["classwise P"] == 0.75
    assert abs(r["mean"]["seg P"] - 0.925) < 1e-9
    text = generated.format_generated(r)
    assert "generated-8" in text and "classes 3 found / 2" in text
    assert text.splitlines()[-2].split()[0] == "min"
