"""The operator web page at ``/ui``: static HTML, CSS and JS shipped in the package
(``api/ui/``), no CDN and no build step. The page uses only the public API with the key the
operator pastes in; it renders every name as text (``textContent``), and its content
security policy admits scripts and styles from this origin only."""

from __future__ import annotations

from functools import cache
from importlib import resources

from fastapi import APIRouter
from fastapi.responses import RedirectResponse, Response

from api.errors import ApiError

router = APIRouter(include_in_schema=False)

#: the files of the page, by the name it asks for them, and their media types
ASSETS = {
    "app.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
}
#: the page's images come from the API as blobs (fetched with the key), or from data: URLs
CONTENT_SECURITY_POLICY = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
SECURITY_HEADERS = {
    "Content-Security-Policy": CONTENT_SECURITY_POLICY,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Cache-Control": "no-cache",
}


@cache
def asset(name: str) -> bytes:
    """A file of the page, read once from the package."""
    return resources.files("api").joinpath("ui", name).read_bytes()


@router.get("/")
def root() -> RedirectResponse:
    return RedirectResponse("/ui", status_code=307)


@router.get("/ui")
def page() -> Response:
    return Response(asset("index.html"), media_type="text/html; charset=utf-8",
                    headers=SECURITY_HEADERS)  # fmt: skip


@router.get("/ui/{name}")
def page_asset(name: str) -> Response:
    if name not in ASSETS:
        raise ApiError(404, f"no page asset {name!r}", code="not_found", field="name")
    return Response(asset(name), media_type=ASSETS[name], headers=SECURITY_HEADERS)
