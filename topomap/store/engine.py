"""The store's engine: opening SQLite or PostgreSQL, schema versions, transactions."""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Self

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event, inspect, text
from sqlalchemy.engine import Connection
from sqlalchemy.exc import ArgumentError, IntegrityError, NoSuchModuleError, OperationalError
from sqlalchemy.orm import Session

from topomap.errors import StoreError
from topomap.store.schema import SCHEMA_REVISION
from topomap.store.target import StoreTarget, parse_db

logger = logging.getLogger(__name__)

_MIGRATIONS = Path(__file__).resolve().parent / "migrations"
_SQLITE_BUSY_TIMEOUT_MS = 30_000


def now_ns() -> int:
    """Wall-clock time in ns, the store's timestamps."""
    return time.time_ns()


def install_sqlite_pragmas(engine: Engine) -> None:
    """WAL, busy timeout, foreign keys; BEGIN IMMEDIATE for write transactions."""

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: object, _record: object) -> None:
        dbapi_connection.isolation_level = None  # type: ignore[attr-defined]  # we emit BEGIN
        cursor = dbapi_connection.cursor()  # type: ignore[attr-defined]
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={_SQLITE_BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        is_write = connection.get_execution_options().get("topomap_write", False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if is_write else "BEGIN")


class Database:
    """One store's engine: opens it, checks its schema version, hands out transactions.

    The :class:`~topomap.store.store.Store` and each of its repositories share one
    ``Database``; every repository method runs in one :meth:`read` or :meth:`write` transaction.
    """

    def __init__(self, engine: Engine, target: StoreTarget) -> None:
        self._engine = engine
        self._write_engine = engine.execution_options(topomap_write=True)
        self.target = target
        """Where the store lives; prints with any password redacted."""
        self.url = target.url
        """The SQLAlchemy URL, password included: to open the store again, not to print."""

    @classmethod
    def open(
        cls, db: str | Path | StoreTarget, *, create: bool = True, upgrade: bool = False
    ) -> Self:
        """Open (and by default create) the store at a SQLite path or a database URL.

        Args:
            db: A ``--db`` value, told apart by :func:`~topomap.store.target.parse_db`.
            create: Create the SQLite file or the schema when missing.
            upgrade: Migrate a store of an older schema version.

        Raises:
            StoreError: the file is missing and ``create`` is false, the server cannot be
                reached, the database is not a topomap store, or its schema is of another
                version (``upgrade`` migrates it). Messages show the URL without password.
        """
        target = parse_db(db)
        if target.path is not None and not create and not target.path.exists():
            raise StoreError(f"no store at {target}; create one with `topomap ingest`")
        try:
            engine = create_engine(target.url)
        except (ArgumentError, NoSuchModuleError) as err:
            raise StoreError(f"cannot open store {target}: {err}") from err
        except ModuleNotFoundError as err:
            raise StoreError(
                f"cannot open store {target}: its database driver is not installed ({err}); "
                f"for PostgreSQL: pip install psycopg2-binary"
            ) from err
        try:
            if target.is_sqlite:
                install_sqlite_pragmas(engine)
            database = cls(engine, target)
            database._prepare_schema(create=create, upgrade=upgrade)
        except OperationalError as err:
            engine.dispose()
            raise StoreError(f"cannot open store {target}: {err.orig}") from err
        return database

    def _prepare_schema(self, *, create: bool, upgrade: bool) -> None:
        with self._engine.connect() as conn:
            tables = set(inspect(conn).get_table_names())
            found: str | None = None
            if "alembic_version" in tables:
                found = conn.execute(text("SELECT version_num FROM alembic_version")).scalar()
        if found == SCHEMA_REVISION:
            return
        if found is None and tables - {"alembic_version"}:
            raise StoreError(
                f"{self.target} holds tables {sorted(tables)} but is not a topomap store"
            )
        if found is not None and not upgrade:
            raise StoreError(
                f"store {self.target} has schema version {found!r}; this topomap expects "
                f"{SCHEMA_REVISION!r}; run `topomap db upgrade --db ...` to migrate it"
            )
        if found is None and not create:
            raise StoreError(f"store {self.target} is empty")
        self._migrate()

    def _migrate(self) -> None:
        config = Config()
        config.set_main_option("script_location", str(_MIGRATIONS))
        with self._write_engine.begin() as conn:
            config.attributes["connection"] = conn
            command.upgrade(config, "head")
        logger.info("store %s at schema version %s", self.target, SCHEMA_REVISION)

    def close(self) -> None:
        """Release the database connections."""
        self._engine.dispose()

    @contextlib.contextmanager
    def read(self) -> Iterator[Session]:
        """A read transaction (plain ``BEGIN``)."""
        with Session(self._engine) as session, session.begin():
            yield session

    @contextlib.contextmanager
    def write(self) -> Iterator[Session]:
        """A write transaction (``BEGIN IMMEDIATE`` on SQLite).

        Raises:
            StoreError: the database rejected the write (a constraint failed).
        """
        try:
            with Session(self._write_engine) as session, session.begin():
                yield session
        except IntegrityError as err:
            raise StoreError(f"store {self.target}: write rejected: {err.orig}") from err
