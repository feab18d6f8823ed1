"""Batch reclustering through the real HTTP API and database: clustering versions of a map
filled by the pipeline, their activation (stable ids, aliases, rollback), labels and
sweeps."""

from __future__ import annotations

import pytest

from tests.helpers.app import process_all
from tests.helpers.scenes import BLUE_MUG, BOX, RED_MUG, frame_parts, render, table_world

EYES = [(3.4, 2.8, 1.45), (3.25, 2.95, 1.5), (1.7, 2.9, 1.45)]


def post(api, shot, frame_id, seconds):
    r = api.http.post("/v1/frames", headers=api.headers("robot"),
                      **frame_parts(shot, frame_id, seconds=seconds))  # fmt: skip
    assert r.status_code == 202, r.text


def call(api, method, path, role="operator", status=200, **kw):
    r = api.http.request(method, path, headers=api.headers(role), **kw)
    assert r.status_code == status, r.text
    return r.json() if r.content else None


def graph_state(api):
    """Every segment's (instance, class) as the API reports it, and the live ids."""
    segs = {}
    for i in call(api, "GET", "/v1/instances", params={"map_id": "scene"})["data"]:
        for s in call(api, "GET", f"/v1/instances/{i['instance_id']}/history")["data"]:
            segs[s["segment_id"]] = i["instance_id"]
    classes = {c["class_id"]: sorted(c["instance_ids"])
               for c in call(api, "GET", "/v1/classes")["data"]}  # fmt: skip
    return segs, classes


def recluster(api, **body):
    accepted = call(api, "POST", "/v1/maps/scene/recluster", status=202, json=body)
    process_all(api)
    job = call(api, "GET", f"/v1/jobs/{accepted['job_id']}")
    assert job["state"] == "done", job
    return call(api, "GET", f"/v1/clusterings/{accepted['clustering_id']}")


def activate(api, clustering_id):
    accepted = call(api, "POST", f"/v1/clusterings/{clustering_id}/activate", status=202)
    process_all(api)
    job = call(api, "GET", f"/v1/jobs/{accepted['job_id']}")
    assert job["state"] == "done", job
    return job["result"]


@pytest.fixture
def mugs(api):
    """A red and a blue mug (same shape), each seen from three viewpoints: two classes."""
    world = table_world({"red": RED_MUG, "blue": BLUE_MUG})
    objects = {1: (0, 2.3, 1.9, 0.0), 2: (1, 2.75, 2.15, 0.0)}
    for i, eye in enumerate(EYES):
        post(api, render(world, objects, eye=eye, seed=i), f"mug_{i}", seconds=i)
    assert process_all(api) == len(EYES)
    return api


def test_recluster_with_unchanged_data_and_params_keeps_every_id(mugs):
    api = mugs
    before = graph_state(api)
    c = recluster(api, algorithm="graph")
    assert c["state"] == "ready" and c["algorithm"] == "graph"
    assert c["metrics"]["segments"] == 6 and c["metrics"]["instances"] == 2
    assert c["diff"]["instances"]["counts"]["unchanged"] == 2
    assert c["diff"]["classes"]["counts"]["unchanged"] == 2
    assert graph_state(api) == before  # computing a version changes nothing live
    result = activate(api, c["clustering_id"])
    assert result["slot"] == 1 and result["instance_aliases"] == 0
    assert graph_state(api) == before  # same ids, now served from the other slot
    listed = call(api, "GET", "/v1/clusterings", params={"map_id": "scene"})["data"]
    states = {x["algorithm"]: x["state"] for x in listed}
    assert states == {"graph": "active", "incremental": "inactive"}  # snapshot for rollback


def test_looser_thresholds_merge_classes_keep_the_older_id_and_roll_back(mugs):
    api = mugs
    segs, classes = graph_state(api)
    assert len(classes) == 2
    older, newer = sorted(classes)
    c = recluster(api, algorithm="graph", params={"histogram": 1.0, "dimension_ratio": 0.0,
                                                  "vfh": 10000})  # fmt: skip
    assert c["metrics"]["classes"] == 1
    assert c["diff"]["classes"]["counts"]["merged"] == 1
    activate(api, c["clustering_id"])
    segs_after, classes_after = graph_state(api)
    assert segs_after == segs  # instances untouched
    assert list(classes_after) == [older]  # the older id survives the merge
    assert classes_after[older] == sorted(i for ids in classes.values() for i in ids)
    alias = call(api, "GET", f"/v1/classes/{newer}")
    assert alias["class_id"] == older and alias["resolved_from"] == newer
    # rollback: activate the snapshot of the incremental graph
    snapshot = next(x for x in call(api, "GET", "/v1/clusterings")["data"]
                    if x["algorithm"] == "incremental")  # fmt: skip
    activate(api, snapshot["clustering_id"])
    assert graph_state(api) == (segs, classes)


def test_a_frame_processed_after_activation_joins_the_new_graph(mugs):
    api = mugs
    c = recluster(api, algorithm="graph", params={"histogram": 1.0, "dimension_ratio": 0.0,
                                                  "vfh": 10000})  # fmt: skip
    activate(api, c["clustering_id"])
    _, classes = graph_state(api)
    world = table_world({"red": RED_MUG, "blue": BLUE_MUG})
    objects = {1: (0, 2.3, 1.9, 0.0), 2: (1, 2.75, 2.15, 0.0)}
    post(api, render(world, objects, eye=EYES[0], seed=9), "mug_late", seconds=50)
    assert process_all(api) == 1
    segs, classes_after = graph_state(api)
    assert list(classes_after) == list(classes)  # still one class, same id
    assert sum(1 for s in segs if s.startswith("mug_late")) == 2


def test_graph_reclustering_uses_the_maps_class_rule_unless_asked(mugs):
    api = mugs
    c = recluster(api, algorithm="graph")
    assert c["metrics"]["thresholds"]["min_support"] is None  # single linkage, as the worker
    settings = call(api, "GET", "/v1/maps/scene")["settings"]
    call(api, "PUT", "/v1/maps/scene/settings", role="admin",
         json={**settings, "class_min_support": 0.5})  # fmt: skip
    c = recluster(api, algorithm="graph")
    assert c["metrics"]["thresholds"]["min_support"] == 0.5  # average, as the worker now
    c = recluster(api, algorithm="graph", params={"linkage": "single"})
    assert c["metrics"]["thresholds"]["min_support"] is None
    c = recluster(api, algorithm="graph", params={"linkage": "average", "min_support": 0.2})
    assert c["metrics"]["thresholds"]["min_support"] == 0.2


def test_recluster_and_activation_errors(api):
    call(api, "POST", "/v1/maps/nowhere/recluster", status=404, json={})
    r = api.http.post("/v1/maps/scene/recluster", headers=api.headers("robot"), json={})
    assert r.status_code == 403
    call(api, "PUT", "/v1/maps/scene/settings", role="admin", json={})  # a map, no segments
    empty = call(api, "POST", "/v1/maps/scene/recluster", status=409, json={})
    assert empty["error"]["field"] == "map_id" and "no segments" in empty["error"]["message"]
    world = table_world({"box": BOX})
    post(api, render(world, {1: (0, 2.4, 2.0, 0.0)}, eye=EYES[0]), "b0", seconds=0)
    process_all(api)
    bad = [
        {"algorithm": "nope"},
        {"algorithm": "graph", "params": {"histogram": 2.0}},
        {"algorithm": "graph", "params": {"unknown": 1}},
        {"algorithm": "kmeans-words"},  # k is required
        {"algorithm": "incremental"},
        {"from": "2026-12-14T10:00:00Z", "to": "2026-12-14T09:00:00Z"},
    ]
    for body in bad:
        call(api, "POST", "/v1/maps/scene/recluster", status=422, json=body)
    assert call(api, "GET", "/v1/clusterings")["data"] == []
    call(api, "GET", "/v1/clusterings/99", status=404)
    call(api, "POST", "/v1/clusterings/99/activate", status=404)
    queued = call(api, "POST", "/v1/maps/scene/recluster", status=202, json={})
    call(api, "POST", f"/v1/clusterings/{queued['clustering_id']}/activate", status=409)


def test_labels_are_validated_and_stored(mugs):
    api = mugs
    segs, _ = graph_state(api)
    some = sorted(segs)[:2]
    call(api, "POST", "/v1/labels", status=404, json={"labels": [
        {"segment_id": some[0], "object": "mug-1", "class": "mug"},
        {"segment_id": "no-such-segment", "object": "x", "class": "y"},
    ]})  # fmt: skip
    assert call(api, "GET", "/v1/labels")["data"] == []  # nothing stored
    call(api, "POST", "/v1/labels", status=422, json={"labels": []})
    call(api, "POST", "/v1/labels", status=422,
         json={"labels": [{"segment_id": some[0], "object": "o"}]})  # fmt: skip
    body = {"labels": [{"segment_id": s, "object": f"o{k}", "class": "mug"}
                       for k, s in enumerate(some)]}  # fmt: skip
    assert call(api, "POST", "/v1/labels", json=body) == {"stored": 2}
    listed = call(api, "GET", "/v1/labels", params={"map_id": "scene"})["data"]
    assert [(x["segment_id"], x["class"]) for x in listed] == [(s, "mug") for s in some]


def label_mugs(api):
    """Label each mug segment by its true object: the red mug is left of x = 2.5 m."""
    segs, _ = graph_state(api)
    rows = []
    for sid in segs:
        s = call(api, "GET", f"/v1/segments/{sid}")
        colour = "red" if s["centroid"]["x"] < 2.5 else "blue"
        rows.append({"segment_id": sid, "object": f"{colour}-mug", "class": f"{colour}-mug"})
    call(api, "POST", "/v1/labels", json={"labels": rows})
    return rows


def test_sweep_from_labels_then_activating_its_parameter_set(mugs):
    api = mugs
    label_mugs(api)
    grid = {"histogram_step": 0.05, "dimension_ratio_step": 0.05, "vfh_step": 50}
    accepted = call(api, "POST", "/v1/maps/scene/sweep", status=202, json=grid)
    process_all(api)
    ps = call(api, "GET", f"/v1/parameter-sets/{accepted['parameter_set_id']}")
    assert ps["state"] == "ready", ps
    m = ps["metrics"]
    assert m["labelled_segments"] == 6 and m["classes"] == 2
    assert m["chosen_scores"]["classwise_precision"] == 1.0
    assert len(m["fifths"]) == 5 and m["settings_per_sweep"] == 11 * 11 * 6
    # the red/blue pair was scored with some histogram distance: the chosen H is below it
    assert ps["histogram"] is not None and ps["histogram"] < 1.0
    activated = call(api, "POST", f"/v1/parameter-sets/{ps['parameter_set_id']}/activate",
                     status=202)  # fmt: skip
    process_all(api)
    settings = call(api, "GET", "/v1/maps/scene")["settings"]
    assert settings["histogram_threshold"] == ps["histogram"]
    c = call(api, "GET", f"/v1/clusterings/{activated['clustering_id']}")
    assert c["state"] == "active" and c["metrics"]["classwise_precision"] == 1.0
    assert call(api, "GET", f"/v1/parameter-sets/{ps['parameter_set_id']}")["state"] == "active"


def test_sweep_without_labels_fails_with_the_reason(mugs):
    api = mugs
    accepted = call(api, "POST", "/v1/maps/scene/sweep", status=202, json={})
    process_all(api)
    job = call(api, "GET", f"/v1/jobs/{accepted['job_id']}")
    assert job["state"] == "dead" and "no labelled segments" in job["error"]
    ps = call(api, "GET", f"/v1/parameter-sets/{accepted['parameter_set_id']}")
    assert ps["state"] == "failed" and "no labelled segments" in ps["error"]
    call(api, "POST", f"/v1/parameter-sets/{accepted['parameter_set_id']}/activate", status=409)
    call(api, "POST", "/v1/maps/scene/sweep", status=422, json={"histogram_step": 0})


def test_dp_words_and_kmeans_words_versions(mugs):
    api = mugs
    label_mugs(api)
    dp = recluster(api, algorithm="dp-words", params={"n_scans": 50, "seed": 1})
    m = dp["metrics"]
    assert dp["state"] == "ready" and m["words"] >= 2 and m["vocabulary_artifact"] >= 1
    assert m["segments"] == 6 and 0 <= m["segments_without_words"] <= 6
    assert set(m["pairwise_instances"]) == {"precision", "recall", "f1", "ari"}
    km = recluster(api, algorithm="kmeans-words", params={"k": 2})
    assert km["state"] == "ready" and km["metrics"]["k"] <= 2
