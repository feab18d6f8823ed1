"""ASGI middleware: request-body limit (before parsing), cross-site write refusal and
per-route request metrics."""

from __future__ import annotations

import json
import time
from typing import Any
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from api.metrics import RequestMetrics


class BodyTooLarge(Exception):
    pass


async def send_error(
    send: Send, status: int, code: str, message: str, field: str | None, *, close: bool = False
) -> None:
    """Answer in the API's error format from middleware, before any route runs."""
    body = json.dumps({"error": {"code": code, "message": message, "field": field}}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if close:
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class BodyLimitMiddleware:
    """Answer 413 when Content-Length, or the bytes actually streamed, exceed ``max_bytes``."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None:
            try:
                too_large = int(length) > self.max_bytes
            except ValueError:
                too_large = False
            if too_large:
                await self._reject(send)
                return

        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise BodyTooLarge
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge:
            if not started:
                await self._reject(send)

    async def _reject(self, send: Send) -> None:
        message = f"request body exceeds {self.max_bytes} bytes (OBJECTWORLD_MAX_BODY_BYTES)"
        await send_error(send, 413, "payload_too_large", message, "body", close=True)


#: methods that change state: refused when a browser says another site sent them
UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def cross_site(headers: dict[bytes, bytes]) -> bool:
    """True when a browser marks the request as sent by another origin: ``Sec-Fetch-Site``
    cross-site/same-site, or an ``Origin`` whose host:port is neither the ``Host`` asked nor
    the ``X-Forwarded-Host`` a reverse proxy names (a page cannot set that header on a
    request to another origin without a preflight, which this API never grants)."""
    fetch_site = headers.get(b"sec-fetch-site", b"").decode("latin-1").lower()
    if fetch_site in ("cross-site", "same-site"):
        return True
    origin = headers.get(b"origin")
    if origin is None:
        return False  # robots, the CLI, curl: no browser, no ambient credentials
    netloc = urlsplit(origin.decode("latin-1")).netloc.lower()
    hosts = {headers.get(b"host", b"").decode("latin-1").lower()}
    forwarded = headers.get(b"x-forwarded-host", b"").decode("latin-1")
    hosts |= {h.strip().lower() for h in forwarded.split(",") if h.strip()}
    return netloc not in hosts


class SameOriginMiddleware:
    """Refuse (403) state-changing requests a browser sent from another origin.

    The API's only credential is the ``X-API-Key`` header, which a cross-site page cannot
    attach without a CORS preflight that this API never grants, so a forged request carries
    no key; this check refuses such a request before any route runs, keyed or not."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope.get("method") in UNSAFE_METHODS:
            if cross_site(dict(scope.get("headers") or [])):
                message = "state-changing request from another origin"
                await send_error(send, 403, "cross_origin", message, "Origin")
                return
        await self.app(scope, receive, send)


class MetricsMiddleware:
    def __init__(self, app: ASGIApp, metrics: RequestMetrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = 500

        async def send_wrapper(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route: Any = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            seconds = time.perf_counter() - start
            self.metrics.observe(scope.get("method", ""), template, status, seconds)
