"""Shared by every test folder: one headless Chromium and one PostgreSQL server per session, the
helper modules' folders on sys.path, and the slow mark for the tests that start a system."""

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


# Fixtures that start a system of their own, each taking seconds: any test that uses one (also
# through another fixture, as ``page`` uses ``browser``) is marked slow.
SLOW_FIXTURES = frozenset({
    "browser",  # headless Chromium
    "postgres_server",  # a throwaway PostgreSQL server
    "ros2_domain",  # rclpy nodes over DDS
    "master",  # a ROS 1 roscore (tests/robot/explorer/test_ros1.py)
    "small_run",  # an exploration of the small simulated site in MuJoCo
})  # fmt: skip


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark slow every test that uses one of SLOW_FIXTURES or runs against PostgreSQL.

    ``scripts/test -m "not slow"`` then leaves out the browser, PostgreSQL, ROS and simulator
    tests; modules and tests that are slow for another reason (a simulated drive, a training)
    carry ``pytest.mark.slow`` themselves.
    """
    slow = pytest.mark.slow
    for item in items:
        uses = set(getattr(item, "fixturenames", ()))
        if uses & SLOW_FIXTURES or item.get_closest_marker("postgres") is not None:
            item.add_marker(slow)


UNMARKED_SLOW_S = 3.0
"""A test that is not marked slow and runs longer than this is named at the end of the run."""

_unmarked_slow: list[tuple[float, str]] = []


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Note the tests outside the slow mark whose call took over UNMARKED_SLOW_S."""
    if (
        report.when == "call"
        and report.duration > UNMARKED_SLOW_S
        and "slow" not in report.keywords
    ):
        _unmarked_slow.append((report.duration, report.nodeid))


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """Name the tests that took long without the slow mark, so they can be marked."""
    if not _unmarked_slow:
        return
    terminalreporter.section(f"not marked slow, over {UNMARKED_SLOW_S:g} s")
    for duration, nodeid in sorted(_unmarked_slow, reverse=True):
        terminalreporter.write_line(f"{duration:6.1f} s  {nodeid}")
