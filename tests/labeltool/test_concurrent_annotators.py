"""Annotators in threads on one SQLite file or one PostgreSQL database: leases and labels."""

from __future__ import annotations

from pathlib import Path

import pytest
from annotators import check, run_annotators
from site_factory import MAP_NAME, write_site

from labeltool.session import MapContext
from topomap.store.store import Store

LABELS = 15
UNDO_EVERY = 4


def _run(db: str, sessions: int) -> None:
    map_id = write_site(db, rows=4, row_length=8, image_size=(32, 24))  # 257 edges, 199 to label
    with Store.open(db, create=False) as store:
        built = store.load_built(map_id)
        assert built is not None
        context = MapContext(store.get_map(MAP_NAME), built.topo)
        names = [f"ann{i}" for i in range(sessions)]
        logs, _ = run_annotators(db, context, names, LABELS, UNDO_EVERY)
        findings = check(store, map_id, logs)
    assert findings.errors == []
    assert [len(log.acked) for log in logs] == [LABELS] * sessions
    assert [len(log.undone) for log in logs] == [LABELS // UNDO_EVERY] * sessions
    assert findings.lost == [] and findings.not_retracted == [] and findings.unexpected == []
    assert findings.double_leases == [] and findings.relabelled == 0


def test_four_sqlite_annotators_never_share_an_edge_and_lose_no_label(tmp_path: Path) -> None:
    _run(str(tmp_path / "site.sqlite"), sessions=4)


@pytest.mark.postgres
def test_postgres_annotators_never_share_an_edge_and_lose_no_label(
    fresh_postgres_url: str,
) -> None:
    _run(fresh_postgres_url, sessions=8)
