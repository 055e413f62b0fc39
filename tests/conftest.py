"""Fixtures shared by every test folder: one headless Chromium and one PostgreSQL server per
session."""

from __future__ import annotations

import shutil
import sys
import uuid
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from pg_server import PostgresServer
    from playwright.sync_api import Browser

TESTS = Path(__file__).resolve().parent


def _helper_folders() -> list[str]:
    """The test folders that hold a helper module (a ``.py`` that is neither a test nor a
    conftest), such as ``tests/topomap/store`` with ``store_factories.py``.

    Raises:
        pytest.UsageError: two helper modules share a name, so one would hide the other.
    """
    helpers = sorted(
        path
        for path in TESTS.rglob("*.py")
        if not (path.name.startswith("test_") or path.name == "conftest.py")
    )
    names = Counter(path.name for path in helpers)
    if clashes := sorted(name for name, count in names.items() if count > 1):
        found = [str(path.relative_to(TESTS)) for path in helpers if path.name in clashes]
        raise pytest.UsageError(f"helper modules share a name under tests/: {found}")
    return sorted({str(path.parent) for path in helpers})


# Test modules import their folder's helpers by plain name (``from store_factories import
# ROBOTS``). The importlib import mode (pyproject.toml), which lets test modules of two folders
# share a name as the packages they mirror do (tests/topomap/test_cli.py,
# tests/labeltool/test_cli.py), puts no folder on sys.path; this puts the helpers' folders there.
# Helper module names must stay unique across tests/.
sys.path.extend(folder for folder in _helper_folders() if folder not in sys.path)

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    """Debian's Chromium through Playwright's sync API (one per session: the sync API allows
    only one running instance per thread, so every browser test shares it)."""
    executable = shutil.which("chromium")
    if executable is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable, args=CHROMIUM_FLAGS)
        yield browser
        browser.close()


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """A throwaway PostgreSQL server on loopback, shared by every test of the session.

    fsync is off: the tests check behaviour, not durability across power loss.
    """
    pytest.importorskip("psycopg2", reason="psycopg2-binary is not installed")
    from pg_server import PostgresUnavailableError, running_postgres

    try:
        with running_postgres({"fsync": "off", "full_page_writes": "off"}) as server:
            yield server
    except PostgresUnavailableError as err:
        pytest.skip(str(err))


@pytest.fixture(scope="session")
def postgres_url(postgres_server: PostgresServer) -> str:
    """One database shared by the session's tests (each test makes maps of its own)."""
    return postgres_server.create_database("maps")


@pytest.fixture
def fresh_postgres_url(postgres_server: PostgresServer) -> str:
    """An empty database of the test's own on the shared server."""
    return postgres_server.create_database(f"t{uuid.uuid4().hex[:16]}")
