"""The OpenAPI schema says what validation requires, as schemathesis' full mode checks it
(`make fuzz`): the findings it made, each as a test on the real app."""

from __future__ import annotations

from tests.helpers import frames as f


def test_405_allow_names_every_method_of_the_path(api):
    admin = api.headers("admin")
    r = api.http.request("OPTIONS", "/v1/schedules/1", headers=admin)
    assert r.status_code == 405 and r.headers["Allow"] == "DELETE, GET, PATCH"
    r = api.http.request("OPTIONS", "/v1/frames", headers=admin)
    assert r.headers["Allow"] == "GET, POST"
    r = api.http.request("OPTIONS", "/v1/maps/m1/regions/table", headers=admin)
    assert r.headers["Allow"] == "DELETE, PUT"


def test_a_body_that_is_not_text_is_a_documented_400_and_bad_json_a_422_naming_the_body(api):
    headers = {**api.headers("operator"), "Content-Type": "application/json"}
    r = api.http.post("/v1/labels", headers=headers, content=b'"\xff\xfe"')
    assert r.status_code == 400 and r.json()["error"]["field"] == "body"
    r = api.http.post("/v1/labels", headers=headers, content=b"{not json")
    assert r.status_code == 422 and r.json()["error"]["field"] == "body"
    paths = api.http.get("/openapi.json").json()["paths"]
    for path, operations in paths.items():
        for method, op in operations.items():
            if "requestBody" in op:
                assert "400" in op["responses"], (method, path)


def test_cursors_have_patterns_and_any_matching_one_pages(api):
    op = api.headers("operator")
    for path in ("/v1/classes", "/v1/instances", "/v1/clusterings", "/v1/instances/1/history"):
        r = api.http.get(path, headers=op, params={"cursor": "x9"})
        assert r.status_code == 422 and r.json()["error"]["field"] == "cursor", path
    assert api.http.get("/v1/classes", headers=op, params={"cursor": "7"}).status_code == 200
    history = api.http.get("/v1/classes/1/history", headers=op, params={"cursor": "1.5|s-1"})
    assert history.status_code == 404  # a schema-valid cursor: the class does not exist
    api.http.post("/v1/frames", headers=api.headers("robot"),
                  **f.multipart(f.meta(frame_id="f1"), f.color_png(), f.depth_png()))  # fmt: skip
    newest = {"order": "newest", "cursor": "f1"}
    assert api.http.get("/v1/frames", headers=op, params=newest).json()["data"] == []
    newest["cursor"] = "nosuch"
    r = api.http.get("/v1/frames", headers=op, params=newest)
    assert r.status_code == 404 and r.json()["error"]["field"] == "cursor"


def test_numbers_and_flags_are_json_numbers_and_booleans_not_strings(api):
    op, admin = api.headers("operator"), api.headers("admin")
    api.http.post("/v1/frames", headers=api.headers("robot"),
                  **f.multipart(f.meta(map_id="m1"), f.color_png(), f.depth_png()))  # fmt: skip
    for body, field in (({"disappearance": "yes"}, "disappearance"),
                        ({"keyframe_depth_share": "0.5"}, "keyframe_depth_share"),
                        ({"disappearance": 1}, "disappearance")):  # fmt: skip
        r = api.http.put("/v1/maps/m1/settings", headers=admin, json=body)
        assert r.status_code == 422 and r.json()["error"]["field"] == field, body
    r = api.http.put("/v1/maps/m1/settings", headers=admin, json={"keyframe_depth_share": 0})
    assert r.status_code == 200  # an integer is a number
    region = {"polygon": [[0, 0], [1, 0], [1, 1, 5]]}
    r = api.http.put("/v1/maps/m1/regions/table", headers=op, json=region)
    assert r.status_code == 422 and r.json()["error"]["field"].startswith("polygon")
    r = api.http.get("/v1/maps/m1/objects", headers=op, params={"bbox": "1e3,0,1,1"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "bbox"


def test_the_schema_states_cross_field_rules_and_links_creators_to_readers(api):
    schema = api.http.get("/openapi.json").json()
    recluster = schema["components"]["schemas"]["ReclusterIn"]
    assert {"graph", "dp-words", "kmeans-words"} == {
        b["properties"]["algorithm"]["const"] for b in recluster["anyOf"] if "required" in b
    }
    r = api.http.post("/v1/maps/m1/recluster", headers=api.headers("operator"),
                      json={"algorithm": "incremental"})  # fmt: skip
    assert r.status_code == 422 and r.json()["error"]["field"] == "algorithm"
    assert len(schema["components"]["schemas"]["ScheduleIn"]["anyOf"]) == 2
    paths = schema["paths"]
    links = paths["/v1/frames"]["post"]["responses"]["202"]["links"]
    frame = links["frame"]
    assert frame["parameters"] == {"frame_id": "$response.body#/frame_id"}
    get_frame = paths["/v1/frames/{frame_id}"]["get"]["operationId"]
    assert frame["operationId"] == get_frame
    assert "links" in paths["/v1/schedules"]["post"]["responses"]["201"]
