"""A throwaway PostgreSQL server (Debian's postgresql) in a temp folder, on loopback only.

Used by the test fixtures (``tests/conftest.py``) and by ``benchmarks/bench_label.py``. The
server runs as the ``postgres`` user when we are root (initdb refuses root), trusts local
connections as user ``topomap`` and listens on 127.0.0.1 at a free port.
"""

from __future__ import annotations

import contextlib
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import create_engine, text

USER = "topomap"


class PostgresUnavailableError(RuntimeError):
    """The machine cannot run a throwaway server (not installed, no ``postgres`` user)."""


@dataclass(frozen=True, slots=True)
class PostgresServer:
    """A running server: connect as :data:`USER` over TCP to 127.0.0.1."""

    port: int

    def url(self, database: str) -> str:
        """SQLAlchemy URL of one database on the server."""
        return f"postgresql+psycopg2://{USER}@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        """Create an empty database; returns its URL."""
        engine = create_engine(self.url("postgres"), isolation_level="AUTOCOMMIT")
        try:
            with engine.connect() as conn:
                conn.execute(text(f'CREATE DATABASE "{name}"'))
        finally:
            engine.dispose()
        return self.url(name)


def _bin_dir() -> Path:
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"))
    if not found:
        raise PostgresUnavailableError(
            "PostgreSQL is not installed (apt-get install -y postgresql)"
        )
    return found[-1].parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def running_postgres(settings: Mapping[str, str] | None = None) -> Iterator[PostgresServer]:
    """Start a server in a fresh temp folder, yield it, then stop it and delete the folder.

    Args:
        settings: Extra server settings (``-c NAME=VALUE``), e.g. ``{"fsync": "off"}``.

    Raises:
        PostgresUnavailableError: no PostgreSQL binaries, or root without a ``postgres`` user.
    """
    bin_dir = _bin_dir()
    prefix: list[str] = []
    if os.geteuid() == 0:
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            raise PostgresUnavailableError(
                "running as root and there is no 'postgres' user"
            ) from None
        prefix = ["runuser", "-u", "postgres", "--"]
    # Not under pytest's tmp dir: its 0700 parents would keep the postgres user out.
    root = Path(tempfile.mkdtemp(prefix="topomap-pg-"))
    data = root / "data"
    if prefix:
        shutil.chown(root, "postgres")

    def run(*args: str) -> None:
        done = subprocess.run([*prefix, *args], capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(args)} failed ({done.returncode}): {done.stderr}")

    port = _free_port()
    options = f"-p {port} -k {root} -c listen_addresses=127.0.0.1"
    options += "".join(f" -c {k}={v}" for k, v in (settings or {}).items())
    try:
        run(str(bin_dir / "initdb"), "-D", str(data), "--auth=trust", "-U", USER)
        run(str(bin_dir / "pg_ctl"), "-D", str(data), "-w", "-l", str(root / "log"), "-o",
            options, "start")  # fmt: skip
        try:
            yield PostgresServer(port)
        finally:
            run(str(bin_dir / "pg_ctl"), "-D", str(data), "-w", "-m", "fast", "stop")
    finally:
        shutil.rmtree(root, ignore_errors=True)
