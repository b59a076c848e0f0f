"""A throw-away PostgreSQL 15 cluster for tests and benchmarks: ``initdb`` into a temporary
directory as the ``postgres`` user, ``pg_ctl`` on a free port with its socket in that
directory, one database per caller. Nothing needs to run beforehand."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

PG_BIN = Path(os.environ.get("SAMIL_PG_BIN", "/usr/lib/postgresql/15/bin"))


def available() -> str | None:
    """None if a cluster can be started here, else why not."""
    if not (PG_BIN / "initdb").is_file():
        return f"no PostgreSQL binaries in {PG_BIN} (SAMIL_PG_BIN)"
    if os.geteuid() == 0 and shutil.which("runuser") is None:
        return "running as root without runuser"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresCluster:
    """``start()`` / ``stop()`` / ``restart()`` a cluster in a new directory under the system
    temporary directory (every parent must be searchable by ``postgres``, which pytest's 0700
    ``tmp_path`` is not); ``url(db)`` is the SQLAlchemy URL of a database ``create_database``
    made; ``remove()`` stops it and deletes the directory."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="samil-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "postgres.log"
        self.port = _free_port()
        self.user = "postgres"

    def _run(self, *args: str, check: bool = True) -> subprocess.CompletedProcess:
        cmd = [str(PG_BIN / args[0]), *args[1:]]
        if os.geteuid() == 0:
            cmd = ["runuser", "-u", "postgres", "--", *cmd]
        return subprocess.run(cmd, check=check, capture_output=True, text=True, timeout=120)

    def start(self) -> PostgresCluster:
        if os.geteuid() == 0:
            shutil.chown(self.root, "postgres", "postgres")
        else:
            self.user = os.environ.get("USER", "postgres")
        if not (self.data / "PG_VERSION").is_file():
            self._run("initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres", "-E", "UTF8")
            self.user = "postgres"
            with open(self.data / "postgresql.conf", "a") as f:
                # a test database: durability off, enough connections for several processes
                f.write("fsync = off\nsynchronous_commit = off\nfull_page_writes = off\n")
                f.write("max_connections = 200\nshared_buffers = 64MB\n")
        self._ctl("start")
        return self

    def _ctl(self, what: str) -> None:
        opts = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1"
        args = ["pg_ctl", "-D", str(self.data), "-l", str(self.log), "-w", "-t", "60"]
        if what == "start":
            args += ["-o", opts]
        else:
            args += ["-m", "fast"]
        r = self._run(*args, what, check=False)
        if r.returncode != 0:
            tail = self.log.read_text()[-2000:] if self.log.is_file() else ""
            raise RuntimeError(f"pg_ctl {what} failed: {r.stdout}{r.stderr}\n{tail}")

    def stop(self) -> None:
        if (self.data / "postmaster.pid").is_file():
            self._ctl("stop")

    def restart(self, down_s: float = 0.0) -> None:
        """Stop (fast: open connections are cut), stay down ``down_s`` seconds, start again."""
        self._ctl("stop")
        time.sleep(down_s)
        self._ctl("start")

    def remove(self) -> None:
        try:
            self.stop()
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

    def create_database(self, name: str) -> str:
        r = self._run("psql", "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres",
                      "-c", f'CREATE DATABASE "{name}"', check=False)  # fmt: skip
        if r.returncode != 0 and "already exists" not in r.stderr:
            raise RuntimeError(r.stderr)
        return self.url(name)

    def url(self, name: str) -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{name}"
