"""Fixtures shared by every test folder: one headless Chromium and one PostgreSQL server per
session."""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest
from pg_server import PostgresServer, PostgresUnavailableError, running_postgres

if TYPE_CHECKING:
    from playwright.sync_api import Browser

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
