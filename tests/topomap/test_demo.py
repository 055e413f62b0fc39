"""`topomap demo`: the README's first command, on the shipped sample recording."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from topomap.cli import main
from topomap.store.store import Store


@pytest.mark.slow
def test_demo_ingests_the_sample_once_and_migrates_an_old_store(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "demo.sqlite"
    assert main(["demo", "--db", str(db), "--no-label"]) == 0
    first = capsys.readouterr().out
    assert f"ingested into {db}, map 'sample'" in first
    with Store.open(db, create=False) as store:
        info = store.get_map("sample")
        stats = store.stats(info.id)
    assert info.site == "sim-7-20x20" and stats.to_dict()["nodes"]
    # An older schema (here the first one) is migrated in place, and ingest is idempotent.
    con = sqlite3.connect(db)
    con.execute("DROP TABLE image_labels")  # schema 0002's
    con.execute("ALTER TABLE models DROP COLUMN parent")  # schema 0003's
    con.execute("UPDATE alembic_version SET version_num = '0001'")
    con.commit()
    con.close()
    assert main(["demo", "--db", str(db), "--no-label"]) == 0
    assert f"already in {db}, map 'sample'" in capsys.readouterr().out
