from __future__ import annotations

import inspect
import logging
import socket
import typing
from pathlib import Path

import pytest

from topomap.cli import _commands, main
from topomap.errors import StoreError
from topomap.store import Store
from topomap.store.target import StoreTarget, parse_db, redact_url


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_parse_db_tells_a_sqlite_path_from_a_url(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    relative = parse_db("runs/a.sqlite")
    assert relative.path == tmp_path / "runs" / "a.sqlite" and relative.is_sqlite
    assert relative.url == f"sqlite:///{tmp_path}/runs/a.sqlite"
    assert parse_db(tmp_path / "b.sqlite").path == tmp_path / "b.sqlite"
    assert parse_db(f"sqlite:///{tmp_path}/c.sqlite").path == tmp_path / "c.sqlite"
    assert parse_db("sqlite:///rel.sqlite").path == tmp_path / "rel.sqlite"
    server = parse_db("postgresql://nobody@127.0.0.1:5999/topomap")
    assert server.path is None and not server.is_sqlite
    assert server.url == "postgresql://nobody@127.0.0.1:5999/topomap"
    assert parse_db(server) is server
    assert parse_db("sqlite://").path is None


def test_a_password_is_redacted_wherever_a_target_is_shown() -> None:
    target = parse_db("postgresql+psycopg2://lab:s3cret@db.lab:5432/topomap")
    assert target.url == "postgresql+psycopg2://lab:s3cret@db.lab:5432/topomap"
    assert str(target) == "postgresql+psycopg2://lab:***@db.lab:5432/topomap"
    assert "s3cret" not in repr(target) and "s3cret" not in f"{target}"
    assert redact_url("postgresql://u:pw@h/db") == "postgresql://u:***@h/db"
    assert redact_url("postgresql://u:pw@h:notaport/db") == "postgresql://u:***@h:notaport/db"
    with pytest.raises(StoreError, match=r"'postgresql://u:\*\*\*@h:x/db' is not a database URL"):
        parse_db("postgresql://u:pw@h:x/db")


def test_stats_on_a_postgres_url_reaches_for_the_server_and_hides_the_password(
    caplog: pytest.LogCaptureFixture,
) -> None:
    pytest.importorskip("psycopg2", reason="psycopg2-binary is not installed")
    port = _free_port()  # nothing listens there
    url = f"postgresql://nobody:s3cret@127.0.0.1:{port}/topomap"
    with caplog.at_level(logging.ERROR):
        assert main(["stats", "--db", url]) == 2
    assert f"cannot open store postgresql://nobody:***@127.0.0.1:{port}/topomap" in caplog.text
    assert "no store at" not in caplog.text and "s3cret" not in caplog.text


def test_an_unknown_database_dialect_is_a_store_error() -> None:
    with pytest.raises(StoreError, match=r"cannot open store nosuchdb://u:\*\*\*@h/db"):
        Store.open("nosuchdb://u:pw@h/db")


def test_every_command_takes_db_as_text_for_parse_db() -> None:
    """pathlib folds the '//' of a URL, so no command may take --db as a Path."""
    found = []
    for name, load in _commands().items():
        command = load()
        if "db" in inspect.signature(command).parameters:
            hint = typing.get_type_hints(command)["db"]
            found.append(name)
            assert hint is str, f"topomap {name}: --db is {hint}, not str"
    assert {"stats", "ingest", "label", "train.trav", "sim.label", "demo"} <= set(found)


def test_store_target_is_what_the_store_reports(tmp_path: Path) -> None:
    with Store.open(tmp_path / "s.sqlite") as store:
        assert isinstance(store.target, StoreTarget)
        assert store.target.path == tmp_path / "s.sqlite"
        with pytest.raises(StoreError, match=rf"no map 'x' in {tmp_path}/s.sqlite"):
            store.get_map("x")
