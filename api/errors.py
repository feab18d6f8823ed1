"""Error answers ``{"error": {"code", "message", "field"}}`` for every failure path."""

from __future__ import annotations

import logging
import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pymongo.errors import ConnectionFailure
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.errors import (
    AlreadyExists,
    ConfigError,
    Conflict,
    DatabaseUnavailable,
    Gone,
    NotFound,
    PermissionDenied,
    QueueFull,
    ServiceError,
    ValidationFailed,
)

log = logging.getLogger(__name__)

HTTP_METHODS = {"GET", "POST", "PUT", "PATCH", "DELETE"}

#: seconds a client is told to wait when the database does not answer
DATABASE_RETRY_AFTER_S = 5

STATUS_BY_ERROR: dict[type[ServiceError], int] = {
    ValidationFailed: 422,
    NotFound: 404,
    Gone: 410,
    Conflict: 409,
    AlreadyExists: 409,
    PermissionDenied: 403,
    QueueFull: 429,
    DatabaseUnavailable: 503,
    ConfigError: 500,
}

CODE_BY_STATUS = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    413: "payload_too_large",
    415: "unsupported_media_type",
    422: "validation_error",
    429: "queue_full",
    500: "internal_error",
    503: "unavailable",
}


class ApiError(Exception):
    """Raised by routes and dependencies for a specific HTTP answer."""

    def __init__(
        self,
        status: int,
        message: str,
        *,
        field: str | None = None,
        code: str | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.field = field
        self.code = code or CODE_BY_STATUS.get(status, "error")
        self.headers = headers


def error_response(
    status: int,
    code: str,
    message: str,
    field: str | None = None,
    headers: dict[str, str] | None = None,
    errors: list[dict[str, Any]] | None = None,
) -> JSONResponse:
    body: dict[str, Any] = {"error": {"code": code, "message": message, "field": field}}
    if errors and len(errors) > 1:
        body["error"]["errors"] = errors
    return JSONResponse(body, status_code=status, headers=headers)


def _loc_to_field(loc: tuple[Any, ...]) -> str | None:
    parts = [str(p) for p in loc if p not in ("body", "query", "path", "header")]
    return ".".join(parts) or None


def allowed_methods(request: Request) -> list[str]:
    """The methods the OpenAPI schema documents for this request's path (for ``Allow``;
    Starlette's 405 names those of the first route of the path only)."""
    templates = getattr(request.app.state, "path_templates", None)
    if templates is None:
        templates = []
        for path, operations in request.app.openapi()["paths"].items():
            regex = re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(path))
            methods = sorted(m.upper() for m in operations if m.upper() in HTTP_METHODS)
            templates.append((re.compile(f"^{regex}$"), methods))
        request.app.state.path_templates = templates
    path = request.url.path
    return sorted({m for regex, methods in templates if regex.match(path) for m in methods})


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def _api_error(_: Request, exc: ApiError) -> JSONResponse:
        return error_response(exc.status, exc.code, exc.message, exc.field, exc.headers)

    @app.exception_handler(ServiceError)
    async def _service_error(_: Request, exc: ServiceError) -> JSONResponse:
        status = next((s for cls, s in STATUS_BY_ERROR.items() if isinstance(exc, cls)), 500)
        headers = {"Retry-After": str(exc.retry_after_s)} if isinstance(exc, QueueFull) else None
        if isinstance(exc, DatabaseUnavailable):
            headers = {"Retry-After": str(DATABASE_RETRY_AFTER_S)}
        if status >= 500:
            log.error("service error: %s", exc.message, extra={"action": "error"})
        errors = exc.errors if isinstance(exc, ValidationFailed) else None
        return error_response(status, exc.code, exc.message, exc.field, headers, errors)

    @app.exception_handler(ConnectionFailure)
    async def _database_down(_: Request, exc: ConnectionFailure) -> JSONResponse:
        # AutoReconnect, ServerSelectionTimeoutError, NetworkTimeout: the database is away
        # for now; pymongo reconnects by itself once it answers again
        log.warning("database unavailable: %s", exc, extra={"action": "error"})
        return error_response(
            503, "database_unavailable", "the database does not answer; try again shortly",
            headers={"Retry-After": str(DATABASE_RETRY_AFTER_S)},
        )  # fmt: skip

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        found = exc.errors() or [{"loc": (), "msg": "invalid request"}]
        errors = [
            {
                "field": "body"
                if e.get("type") == "json_invalid"
                else _loc_to_field(tuple(e.get("loc", ()))),
                "message": str(e["msg"]),
            }
            for e in found
        ]
        field, msg = errors[0]["field"], str(errors[0]["message"])
        message = f"{field}: {msg}" if field else msg
        return error_response(422, "validation_error", message, field, errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = CODE_BY_STATUS.get(exc.status_code, "error")
        headers = dict(exc.headers) if exc.headers else None
        field = None
        if exc.status_code == 405:
            # Starlette names the methods of the first route of the path only
            headers = {**(headers or {}), "Allow": ", ".join(allowed_methods(request))}
        elif exc.status_code == 400 and "parsing the body" in str(exc.detail):
            field = "body"
        return error_response(exc.status_code, code, str(exc.detail), field, headers)

    @app.exception_handler(Exception)
    async def _unexpected(_: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error", extra={"action": "error"})
        return error_response(500, "internal_error", "internal error; see the service log")
