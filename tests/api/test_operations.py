"""/healthz, /readyz, /metrics, OpenAPI and the error format of unknown routes."""

from __future__ import annotations

from tests.helpers import frames as f
from tests.helpers.app import process_all


def test_healthz_needs_no_key(api):
    assert api.http.get("/healthz").json() == {"status": "ok"}


def test_readyz_reports_pending_migrations(api):
    assert api.http.get("/readyz").json()["status"] == "ok"
    api.ctx.store.db["migrations"].delete_many({})
    response = api.http.get("/readyz")
    assert response.status_code == 503 and "0001_initial" in response.json()["pending_migrations"]


def test_metrics_counts_frames_jobs_and_latency(api):
    for seed in range(2):
        api.http.post(
            "/v1/frames",
            headers=api.headers("robot"),
            **f.multipart(f.meta(), f.color_png(seed=seed), f.depth_png()),
        )
    process_all(api)
    response = api.http.get("/metrics")
    assert response.headers["content-type"].startswith("text/plain; version=")
    text = response.text
    assert "objectworld_frames_received_total 2.0" in text
    assert 'objectworld_frames{state="processed"} 2.0' in text
    assert 'objectworld_jobs{state="done"} 2.0' in text
    assert 'objectworld_jobs{state="queued"} 0.0' in text
    assert "objectworld_frame_latency_seconds_count 2.0" in text
    assert 'objectworld_frame_latency_seconds_bucket{le="+Inf"} 2.0' in text
    # per-route latency histograms, and the process's own figures
    post = 'method="POST",route="/v1/frames",status="202"'
    assert f"objectworld_http_request_duration_seconds_count{{{post}}} 2.0" in text
    assert f'objectworld_http_request_duration_seconds_bucket{{le="+Inf",{post}}} 2.0' in text
    assert "process_resident_memory_bytes " in text and "python_gc_objects_collected_total" in text
    assert "python_info{" in text


def test_unknown_route_and_method_use_the_error_format(api):
    response = api.http.get("/v1/nothing-here")
    assert response.status_code == 404 and response.json()["error"]["code"] == "not_found"
    response = api.http.delete("/healthz")
    assert response.status_code == 405
    assert response.json()["error"]["code"] == "method_not_allowed"


def test_openapi_documents_the_frame_contract(api):
    schema = api.http.get("/openapi.json").json()
    body = schema["paths"]["/v1/frames"]["post"]["requestBody"]["content"]
    assert set(body["multipart/form-data"]["schema"]["required"]) == {"meta", "color", "depth"}
    assert "/v1/jobs/{job_id}" in schema["paths"]
    assert schema["components"]["securitySchemes"]["APIKeyHeader"]["name"] == "X-API-Key"
    # every keyed route documents the errors any of them may answer
    for path, methods in schema["paths"].items():
        for method, op in methods.items():
            if path not in ("/healthz", "/readyz", "/metrics"):
                assert {"401", "403", "422", "503"} <= set(op["responses"]), (method, path)


def test_admin_key_endpoints(api):
    admin = api.headers("admin")
    created = api.http.post(
        "/v1/admin/keys", headers=admin, json={"role": "robot", "name": "r9", "robot_id": "r9"}
    )
    assert created.status_code == 201
    key = created.json()
    assert key["api_key"].startswith("ow_") and key["robot_id"] == "r9"
    listed = api.http.get("/v1/admin/keys", headers=admin).json()
    assert key["key_id"] in [k["key_id"] for k in listed["data"]]
    assert all("api_key" not in k for k in listed["data"])
    assert api.http.get("/v1/admin/keys", headers=api.headers("operator")).status_code == 403
    assert api.http.delete(f"/v1/admin/keys/{key['key_id']}", headers=admin).status_code == 204
    parts = f.multipart(f.meta(robot_id="r9"), f.color_png(), f.depth_png())
    revoked = api.http.post("/v1/frames", headers={"X-API-Key": key["api_key"]}, **parts)
    assert revoked.status_code == 401
    assert api.http.delete(f"/v1/admin/keys/{key['key_id']}", headers=admin).status_code == 404


def test_a_database_outage_is_503_with_retry_after_and_readyz_answers_at_once(api, monkeypatch):
    import time

    import pymongo
    from pymongo.errors import AutoReconnect

    def away(*args, **kwargs):
        raise AutoReconnect("connection refused")

    monkeypatch.setattr(type(api.ctx.world.current()), "classes", away)
    r = api.http.get("/v1/classes", headers=api.headers("operator"))
    assert r.status_code == 503 and r.headers["Retry-After"] == "5"
    assert r.json()["error"]["code"] == "database_unavailable"
    # a database that does not answer at all: the client would wait 5 s to select it
    gone = pymongo.MongoClient("mongodb://127.0.0.1:1", serverSelectionTimeoutMS=5000)
    monkeypatch.setattr(api.ctx.store, "db", gone["objectworld"])
    start = time.monotonic()
    r = api.http.get("/readyz")
    assert r.status_code == 503 and r.json()["status"] == "unavailable"
    assert time.monotonic() - start < 4.5  # the readiness timeout, not server selection
    gone.close()


def test_metrics_key_and_the_database_read_at_most_every_few_seconds(api, monkeypatch):
    from pydantic import SecretStr

    calls = []
    counts = api.ctx.jobs.count_by_state
    monkeypatch.setattr(api.ctx.jobs, "count_by_state", lambda: calls.append(1) or counts())
    for _ in range(3):
        assert api.http.get("/metrics").status_code == 200
    assert len(calls) == 1  # a scraper's every call does not query the database
    api.ctx.settings = api.ctx.settings.model_copy(update={"metrics_key": SecretStr("k" * 20)})
    assert api.http.get("/metrics").status_code == 401
    wrong = api.http.get("/metrics", headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 401 and wrong.json()["error"]["field"] == "authorization"
    right = api.http.get("/metrics", headers={"Authorization": "Bearer " + "k" * 20})
    assert right.status_code == 200 and "objectworld_jobs" in right.text


def test_job_counts_are_read_now_not_from_the_metrics_cache(api):
    assert api.http.get("/metrics").status_code == 200  # fills the metrics' cache
    api.http.post("/v1/frames", headers=api.headers("robot"),
                  **f.multipart(f.meta(), f.color_png(), f.depth_png()))  # fmt: skip
    counts = api.http.get("/v1/jobs/counts", headers=api.headers("operator")).json()
    assert counts["queued"] == 1
    assert api.http.get("/v1/jobs/counts", headers=api.headers("robot")).status_code == 403
