"""Where a store lives: one rule that tells a SQLite file from a database server's URL.

Every ``--db`` arrives as text and goes through :func:`parse_db`: text that starts with a URL
scheme (``postgresql://``, ``postgresql+psycopg2://``, ``sqlite:///``) is a SQLAlchemy URL,
anything else a SQLite file. A :class:`StoreTarget` prints as its redacted form, so a password
in a URL never reaches a log line or an error message.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from topomap.errors import StoreError

_URL_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")
_IN_MEMORY = ("", ":memory:")


@dataclass(frozen=True, slots=True)
class StoreTarget:
    """A store's address: the SQLAlchemy URL to connect with and, for SQLite, its file."""

    url: str = field(repr=False)
    """The SQLAlchemy URL, password included: for ``create_engine`` only, never for messages."""
    display: str
    """The URL with its password replaced by ``***`` (or the SQLite file): for messages."""
    path: Path | None = None
    """The SQLite file (absolute); None for a database server or an in-memory SQLite."""

    @property
    def is_sqlite(self) -> bool:
        """Whether the store is SQLite (a file or in memory)."""
        return self.url.startswith("sqlite")

    def __str__(self) -> str:
        return self.display


def redact_url(url: str) -> str:
    """``url`` with its password, if any, replaced by ``***`` (``postgresql://u:***@host/db``)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        return make_url(url).render_as_string(hide_password=True)
    except (ArgumentError, ValueError):
        # Not parseable as a URL: hide whatever lies between the user and the host.
        return re.sub(r"(://[^:/@]*):[^@]*@", r"\1:***@", url)


def parse_db(db: str | Path | StoreTarget) -> StoreTarget:
    """The store that a ``--db`` value names: a SQLite path or a SQLAlchemy URL.

    Args:
        db: A path to a SQLite file (relative paths are taken from the current folder), a
            database URL such as ``postgresql://user@host/topomap``, or a parsed target.

    Raises:
        StoreError: ``db`` starts like a URL but is not one SQLAlchemy can read; the message
            shows it with any password redacted.
    """
    if isinstance(db, StoreTarget):
        return db
    if isinstance(db, Path) or not _URL_SCHEME.match(db):
        path = Path(db).expanduser().resolve()
        return StoreTarget(url=f"sqlite:///{path}", display=str(path), path=path)
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        url = make_url(db)
    except (ArgumentError, ValueError) as err:
        # from None: the cause's text may quote the URL with its password
        raise StoreError(
            f"--db {redact_url(db)!r} is not a database URL ({type(err).__name__}); give a "
            f"SQLite file or a URL such as 'postgresql://user@host/topomap'"
        ) from None
    if url.get_backend_name() == "sqlite" and (url.database or "") not in _IN_MEMORY:
        path = Path(url.database or "").expanduser().resolve()
        return StoreTarget(url=f"sqlite:///{path}", display=str(path), path=path)
    return StoreTarget(url=db, display=url.render_as_string(hide_password=True))


__all__ = ["StoreTarget", "parse_db", "redact_url"]
