"""Python clients for the SAMIL service (httpx, httpx-sse and pydantic only) and an episode
CLI."""

from clients.samil_client import (
    AsyncSamilClient,
    AsyncSession,
    JobHandle,
    SamilClient,
    SamilError,
    Session,
)

__all__ = ["AsyncSamilClient", "AsyncSession", "JobHandle", "SamilClient", "SamilError", "Session"]
