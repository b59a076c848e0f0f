"""Python client for the SAMIL service (httpx + pydantic only) and an episode CLI."""

from clients.samil_client import JobHandle, SamilClient, SamilError, Session

__all__ = ["JobHandle", "SamilClient", "SamilError", "Session"]
