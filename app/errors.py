"""Domain errors raised below the routers; ``app.main`` maps them to JSON 4xx answers."""

from __future__ import annotations


class ServiceError(Exception):
    status_code = 400

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class NotFound(ServiceError):
    status_code = 404


class Conflict(ServiceError):
    status_code = 409


class Invalid(ServiceError):
    status_code = 422


class TooMany(ServiceError):
    status_code = 429


class NotReady(ServiceError):
    status_code = 503
