"""Service settings (environment variables with the ``SAMIL_`` prefix).

Every field can be set as ``SAMIL_<FIELD>`` (e.g. ``SAMIL_DATA_DIR=/var/lib/samil``). Tests
build their own :class:`Settings` and pass it to :func:`app.main.create_app`.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict
from starlette.requests import Request

REPO_ROOT = Path(__file__).resolve().parent.parent
LOOPBACK_HOSTS = {"127.0.0.1", "::1", "localhost", "ip6-localhost"}


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="SAMIL_", extra="ignore")

    data_dir: Path = Field(Path("data"), description="database, job artifacts, new checkpoints")
    database_url: str | None = Field(
        None, description="any SQLAlchemy URL; default sqlite:///<data_dir>/samil.db (WAL)"
    )
    model_dir: Path = Field(
        REPO_ROOT / "models" / "samil", description="bundled checkpoint registered at start"
    )
    host: str = Field("127.0.0.1", description="address the launcher binds")
    port: int = Field(8000, ge=0, le=65535)
    api_processes: int = Field(
        1, ge=1, le=64, description="API processes app.serve starts (uvicorn workers, one port)"
    )
    auth: Literal["auto", "on", "off"] = Field(
        "auto",
        description="API keys: on = always required; auto = required unless the server listens"
        " on loopback and the request comes from loopback (not through an untrusted proxy);"
        " off = never required. A key that is sent is checked in every mode",
    )
    trusted_proxies: str = Field(
        "",
        description="comma-separated addresses or networks of reverse proxies whose"
        " X-Forwarded-For is used as the client address (e.g. 127.0.0.1,10.0.0.0/8)",
    )
    rate_limit_per_s: float = Field(
        50.0, ge=0, description="requests per second per API key (token bucket; 0 = no limit)"
    )
    rate_limit_burst: int = Field(100, ge=1, description="token bucket size per API key")
    max_active_jobs_per_key: int = Field(
        4, ge=0, description="queued + running jobs per API key (0 = no quota)"
    )
    api_key: str | None = Field(
        None, description="a bootstrap admin API key; stored hashed in the database at start"
    )
    max_batch: int = Field(10_000, ge=1, description="observations per /v1/score request")
    max_body_bytes: int = Field(32 * 1024 * 1024, ge=1024, description="request body cap (413)")
    text_model: str | None = Field(
        None, description="sentence-transformers dir for value texts (default all-MiniLM-L6-v2)"
    )
    torch_threads: int = Field(1, ge=1, description="torch intra-op threads per process")
    warmup: bool = Field(True, description="run a few plans before /readyz says ready")
    max_sessions: int = Field(256, ge=1)
    session_ttl_s: float = Field(900.0, gt=0, description="idle sessions are dropped after this")
    max_simulations: int = Field(512, ge=0, description="cap on SPUCT simulations per request")
    session_step_retries: int = Field(
        5, ge=1, description="SQLite: plans of a step that lost a race for its session, at most"
    )
    model_poll_s: float = Field(
        0.5, gt=0, description="how often an API process checks the registry's active model"
    )
    # worker
    worker_poll_s: float = Field(0.5, gt=0)
    heartbeat_s: float = Field(1.0, gt=0, description="worker heartbeat period")
    heartbeat_timeout_s: float = Field(30.0, gt=0, description="a running job is orphaned after")
    job_max_attempts: int = Field(
        2, ge=1, description="a job orphaned by a dead worker is re-queued until this many tries"
    )
    progress_interval_s: float = Field(1.0, ge=0, description="min seconds between progress rows")
    # Ray
    ray_address: str | None = Field(
        None,
        description="run evaluate episodes and train jobs as Ray tasks: a cluster address,"
        " or 'local' to start Ray in the worker",
    )
    ray_num_cpus: int = Field(2, ge=1, description="CPUs of the Ray that 'local' starts")

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'samil.db').resolve()}"

    @property
    def auth_required(self) -> bool:
        if self.auth == "auto":
            return self.host not in LOOPBACK_HOSTS
        return self.auth == "on"


@lru_cache
def get_settings() -> Settings:
    return Settings()


async def request_settings(request: Request) -> Settings:
    """The settings of the app that serves ``request`` (``create_app(settings)``). It reads app
    state instead of being a dependency override (FastAPI rebuilds every dependant on each
    request while any override is set), and is async so FastAPI runs it without a thread hop."""
    return request.app.state.settings
