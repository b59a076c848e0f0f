"""Access control: who is calling (client address behind trusted proxies, API key, scopes),
per-key rate limits, and what the OpenAPI schema declares for it.

Modes (``SAMIL_AUTH``):

- ``on``: every ``/v1`` endpoint needs a key with its scope (``read`` for GETs, ``write`` for
  POST/DELETE, ``admin`` for model activation).
- ``auto`` (default): the same, except for *local* requests, which need no key: the server
  listens on loopback, the request arrived on loopback and came from loopback. A request that
  carries ``X-Forwarded-For``, ``Forwarded`` or ``X-Real-IP`` from a peer that is not in
  ``SAMIL_TRUSTED_PROXIES`` is never local, so a reverse proxy on the same host never turns
  auth off; from a trusted proxy, the forwarded client address decides.
- ``off``: no key needed.

In every mode a key that is sent is checked: unknown or revoked -> 403, and (unless ``off``)
a key without the scope -> 403. Requests with a key are rate limited per key (429 with
``Retry-After``).
"""

from __future__ import annotations

import ipaddress
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Annotated

from fastapi import Depends, HTTPException, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from starlette.concurrency import run_in_threadpool

from app.keys import KeyInfo, KeyVerifier
from app.settings import Settings, request_settings

FORWARDING_HEADERS = ("x-forwarded-for", "forwarded", "x-real-ip")
_LOCAL_NAMES = {"localhost", "testserver", "testclient"}

api_key_header = APIKeyHeader(
    name="X-API-Key",
    scheme_name="ApiKey",
    auto_error=False,
    description="an API key (`python -m app.keys create NAME`); its scopes are listed per"
    " operation",
)
bearer = HTTPBearer(
    scheme_name="Bearer", auto_error=False, description="the same API key as a bearer token"
)


@dataclass(frozen=True)
class Principal:
    """The caller of one request: a verified key, or a local caller without one."""

    key: KeyInfo | None
    local: bool
    client: str | None

    @property
    def owner(self) -> str:
        """Who owns the jobs it submits (quotas count per owner)."""
        return self.key.id if self.key else "local"


def _ip(host: str | None) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    if not host:
        return None
    try:
        return ipaddress.ip_address(host.strip().strip("[]").split("%")[0])
    except ValueError:
        return None


def is_loopback(host: str | None) -> bool:
    if host in _LOCAL_NAMES:
        return True
    ip = _ip(host)
    return ip is not None and ip.is_loopback


@lru_cache(maxsize=16)
def _networks(spec: str) -> tuple[ipaddress.IPv4Network | ipaddress.IPv6Network, ...]:
    parts = [p.strip() for p in spec.split(",") if p.strip()]
    return tuple(ipaddress.ip_network(p, strict=False) for p in parts)


def is_trusted_proxy(settings: Settings, host: str | None) -> bool:
    ip = _ip(host)
    return ip is not None and any(ip in n for n in _networks(settings.trusted_proxies))


def client_address(settings: Settings, request: Request) -> tuple[str | None, bool]:
    """``(client address, forwarded by an untrusted peer)``. From a trusted proxy, the client is
    the right-most ``X-Forwarded-For`` hop that is not itself a trusted proxy."""
    peer = request.client.host if request.client else None
    forwarded = any(h in request.headers for h in FORWARDING_HEADERS)
    if not forwarded:
        return peer, False
    if not is_trusted_proxy(settings, peer):
        return peer, True
    hops = [h.strip() for h in request.headers.get("x-forwarded-for", "").split(",") if h.strip()]
    client = peer
    for hop in reversed(hops):
        client = hop
        if not is_trusted_proxy(settings, hop):
            break
    return client, False


def is_local(settings: Settings, request: Request) -> bool:
    """A request that ``auto`` lets through without a key."""
    if settings.auth_required:  # listening beyond loopback
        return False
    server = request.scope.get("server")
    if server is not None and not is_loopback(server[0]):
        return False
    client, untrusted_forward = client_address(settings, request)
    return not untrusted_forward and is_loopback(client)


def keys_optional(settings: Settings, request: Request | None) -> bool:
    """Whether this request may come without a key (what the served schema says)."""
    if settings.auth == "off":
        return True
    if settings.auth == "on" or request is None:
        return False
    return is_local(settings, request)


class RateLimiter:
    """Token buckets per key: ``rate`` per second, ``burst`` deep; in memory per process."""

    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, burst
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def take(self, who: str) -> float:
        """0 when allowed, else the seconds until a request would be."""
        if self.rate <= 0:
            return 0.0
        now = time.monotonic()
        with self._lock:
            tokens, t = self._buckets.get(who, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - t) * self.rate)
            if tokens >= 1.0:
                self._buckets[who] = (tokens - 1.0, now)
                return 0.0
            self._buckets[who] = (tokens, now)
            return (1.0 - tokens) / self.rate


def _state(request: Request, settings: Settings) -> tuple[KeyVerifier, RateLimiter]:
    st = request.app.state
    if getattr(st, "key_verifier", None) is None:
        st.key_verifier = KeyVerifier()
        st.rate_limiter = RateLimiter(settings.rate_limit_per_s, settings.rate_limit_burst)
    return st.key_verifier, st.rate_limiter


def authorize(request: Request, settings: Settings, key: str | None, scope: str) -> Principal:
    if key:
        verifier, limiter = _state(request, settings)
        with request.app.state.db.session() as s:
            info = verifier.check(s, key)
        if info is None:
            raise HTTPException(403, "the API key is not valid or was revoked")
        if settings.auth != "off" and not info.allows(scope):
            have = ",".join(sorted(info.scopes))
            raise HTTPException(
                403,
                f"the API key '{info.prefix}...' lacks the '{scope}' scope for this endpoint"
                f" (it has: {have}); change it with: python -m app.keys scopes",
            )
        wait = limiter.take(info.id)
        if wait > 0:
            raise HTTPException(
                429,
                f"rate limit of {settings.rate_limit_per_s:g} requests/s (burst"
                f" {settings.rate_limit_burst}) for this API key reached; retry in {wait:.2f} s",
                headers={"Retry-After": str(max(1, math.ceil(wait)))},
            )
        return Principal(info, is_local(settings, request), client_address(settings, request)[0])
    if keys_optional(settings, request):
        return Principal(None, True, client_address(settings, request)[0])
    raise HTTPException(
        401,
        f"an API key with the '{scope}' scope is required for this endpoint (this request does"
        " not come from loopback, or auth is on): send it as 'X-API-Key: <key>' or"
        " 'Authorization: Bearer <key>' (create one with: python -m app.keys create NAME)",
        headers={"WWW-Authenticate": "Bearer"},
    )


def access(scope: str) -> Callable[..., Principal]:
    """A dependency that admits callers allowed ``scope`` and returns the :class:`Principal`."""

    async def dependency(
        request: Request,
        settings: Annotated[Settings, Depends(request_settings)],
        header_key: Annotated[str | None, Security(api_key_header)] = None,
        token: Annotated[HTTPAuthorizationCredentials | None, Security(bearer)] = None,
    ) -> Principal:
        key = header_key or (token.credentials if token else None)
        if key:  # a database read and, the first time, a slow hash: off the event loop
            principal = await run_in_threadpool(authorize, request, settings, key, scope)
        else:  # no I/O: inline saves the thread hop (about 0.2 ms a request)
            principal = authorize(request, settings, None, scope)
        request.state.principal = principal
        return principal

    return dependency
