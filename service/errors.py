"""Errors raised by the service layer; the API maps each to an HTTP status."""

from __future__ import annotations


class ServiceError(Exception):
    """Base of every service-layer error."""

    code = "service_error"

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class ValidationFailed(ServiceError):
    """Input breaks the contract; nothing was stored. ``errors``: every problem found
    ({"field", "message"}), when there were several; ``field`` names the first."""

    code = "validation_error"

    def __init__(
        self, message: str, *, field: str | None = None, errors: list[dict[str, str]] | None = None
    ) -> None:
        super().__init__(message, field=field)
        self.errors = errors


class NotFound(ServiceError):
    """The named resource does not exist."""

    code = "not_found"


class Gone(ServiceError):
    """The resource existed but was dropped by the retention policy."""

    code = "gone"


class Conflict(ServiceError):
    """The request conflicts with what is stored (e.g. same frame_id, other content)."""

    code = "conflict"


class PermissionDenied(ServiceError):
    """The caller's key may not do this."""

    code = "forbidden"


class QueueFull(ServiceError):
    """Too many queued jobs; the client should retry after ``retry_after_s``."""

    code = "queue_full"

    def __init__(self, message: str, *, retry_after_s: int) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class ConfigError(ServiceError):
    """Settings are unusable (e.g. a placeholder secret in production)."""

    code = "config_error"


class DatabaseUnavailable(ServiceError):
    """The database could not be reached or started."""

    code = "database_unavailable"


class AlreadyExists(ServiceError):
    """An insert hit an existing id (the repository's translation of DuplicateKeyError)."""

    code = "already_exists"
