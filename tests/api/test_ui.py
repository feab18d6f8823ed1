"""The operator page and the API docs as served (no browser: tests/e2e/test_ui_browser.py
drives them in Chromium): offline assets, security headers, page weight, and the API
additions the page relies on (``/v1/me``, newest frames, a map's time range, cross-site
writes refused, region names kept verbatim)."""

from __future__ import annotations

import re

from api.routes.ui import ASSETS
from tests.helpers import frames as f

#: the issue's bound on the page without images
MAX_PAGE_BYTES = 200 * 1024


def post(api, frame_id: str, stamp: str, robot: str = "robot") -> None:
    meta = f.meta(frame_id=frame_id, stamp=stamp)
    r = api.http.post("/v1/frames", headers=api.headers(robot),
                      **f.multipart(meta, f.color_png(), f.depth_png()))  # fmt: skip
    assert r.status_code == 202, r.text


def test_page_is_served_with_a_strict_policy_and_its_assets(api):
    r = api.http.get("/ui")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    policy = r.headers["content-security-policy"]
    assert "script-src 'self'" in policy and "frame-ancestors 'none'" in policy
    assert "unsafe-inline" not in policy and "unsafe-eval" not in policy
    assert r.headers["x-content-type-options"] == "nosniff"
    html = r.text
    referenced = set(re.findall(r'(?:src|href)="(/ui/[^"]+)"', html))
    assert referenced == {f"/ui/{name}" for name in ASSETS}
    assert "<script>" not in html  # no inline script: the policy would refuse it
    total = len(r.content)
    for path in referenced:
        asset = api.http.get(path)
        assert asset.status_code == 200, path
        assert asset.headers["content-type"] == ASSETS[path.rsplit("/", 1)[1]]
        total += len(asset.content)
    assert total <= MAX_PAGE_BYTES
    assert api.http.get("/ui/secret.py").status_code == 404
    assert api.http.get("/ui/..%2Fmain.py").status_code == 404
    root = api.http.get("/", follow_redirects=False)
    assert root.status_code == 307 and root.headers["location"] == "/ui"


def test_page_loads_nothing_from_another_host(api):
    for path in ("/ui", "/ui/app.js", "/ui/style.css"):
        text = api.http.get(path).text
        assert not re.search(r"https?://(?!www\.w3\.org/2000/svg)", text), path


def test_docs_and_redoc_use_local_assets(api):
    for path in ("/docs", "/redoc"):
        r = api.http.get(path)
        assert r.status_code == 200, path
        urls = re.findall(r'(?:src|href)="([^"]+)"', r.text)
        assert urls and all(u.startswith("/") for u in urls), urls
        assert "fonts.googleapis" not in r.text and "cdn.jsdelivr" not in r.text
        for url in urls:
            if url.endswith((".js", ".css")):
                assert api.http.get(url).status_code == 200, url


def test_me_names_the_calling_key(api):
    for role in ("robot", "operator", "admin"):
        r = api.http.get("/v1/me", headers=api.headers(role))
        assert r.status_code == 200 and r.json()["role"] == role
        assert "api_key" not in r.json() and "hash" not in r.json()
    assert api.http.get("/v1/me").status_code == 401
    assert api.http.get("/v1/me", headers={"X-API-Key": "nope"}).status_code == 401


def test_frames_newest_first_with_cursor_and_map_time_range(api):
    stamps = ["2026-12-14T10:00:03Z", "2026-12-14T10:00:01Z", "2026-12-14T10:00:02Z",
              "2026-12-14T10:00:02Z"]  # fmt: skip
    for n, stamp in enumerate(stamps):
        post(api, f"f{n}", stamp)
    op = api.headers("operator")
    seen: list[str] = []
    cursor = None
    while True:
        params = {"order": "newest", "limit": 2, **({"cursor": cursor} if cursor else {})}
        page = api.http.get("/v1/frames", headers=op, params=params).json()
        seen += [d["frame_id"] for d in page["data"]]
        cursor = page["next_cursor"]
        if not cursor:
            break
    assert seen == ["f0", "f3", "f2", "f1"]  # stamp descending, then id descending
    by_id = api.http.get("/v1/frames", headers=op).json()["data"]
    assert [d["frame_id"] for d in by_id] == ["f0", "f1", "f2", "f3"]
    bad = api.http.get("/v1/frames", headers=op, params={"order": "sideways"})
    assert bad.status_code == 422 and bad.json()["error"]["field"] == "order"
    m = api.http.get("/v1/maps/m1", headers=op).json()
    assert m["first_stamp"] == "2026-12-14T10:00:01Z" and m["last_stamp"] == "2026-12-14T10:00:03Z"
    assert api.http.get("/v1/maps", headers=op).json()["data"][0]["last_stamp"] == m["last_stamp"]


def test_cross_site_writes_are_refused_before_any_route(api):
    op = api.headers("operator")
    square = {"polygon": [[0, 0], [1, 0], [1, 1]]}
    host = "testserver"
    forged = {**op, "Origin": "https://evil.example", "Host": host}
    r = api.http.put("/v1/maps/m1/regions/table", headers=forged, json=square)
    assert r.status_code == 403 and r.json()["error"]["code"] == "cross_origin"
    r = api.http.put("/v1/maps/m1/regions/table", headers={**op, "Sec-Fetch-Site": "cross-site"},
                     json=square)  # fmt: skip
    assert r.status_code == 403
    r = api.http.get("/v1/maps/m1/regions", headers=forged)  # reads are not refused
    assert r.status_code == 200 and r.json()["count"] == 0
    same = {**op, "Origin": f"http://{host}", "Host": host, "Sec-Fetch-Site": "same-origin"}
    assert api.http.put("/v1/maps/m1/regions/table", headers=same, json=square).status_code == 200
    assert api.http.put("/v1/maps/m1/regions/t2", headers=op, json=square).status_code == 200
    proxied = {**op, "Origin": "https://ow.lab.example", "Host": "127.0.0.1:8000",
               "X-Forwarded-Host": "ow.lab.example"}  # fmt: skip
    assert api.http.put("/v1/maps/m1/regions/t3", headers=proxied, json=square).status_code == 200


def test_region_names_with_markup_are_kept_verbatim(api):
    op = api.headers("operator")
    square = {"polygon": [[0, 0], [1, 0], [1, 1]]}
    names = ["<script>alert(1)</script>", "shelf 2/top", "Küche & \"bar\""]
    for name in names:
        r = api.http.put(f"/v1/maps/m1/regions/{name}", headers=op, json=square)
        assert r.status_code == 200 and r.json()["name"] == name, r.text
    listed = api.http.get("/v1/maps/m1/regions", headers=op).json()["data"]
    assert sorted(r["name"] for r in listed) == sorted(names)
    assert api.http.delete("/v1/maps/m1/regions/shelf 2/top", headers=op).status_code == 204
    for bad in (" table", "table ", "tab%09le"):  # %09: a tab
        r = api.http.put(f"/v1/maps/m1/regions/{bad}", headers=op, json=square)
        assert r.status_code == 422 and r.json()["error"]["field"] == "name", bad
