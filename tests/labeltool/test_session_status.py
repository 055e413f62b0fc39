"""The status line counts people's work, not the simulator's oracle labels."""

from __future__ import annotations

from pathlib import Path

from labeltool.session import ClientSession, Labeler, LeaseBook, MapContext
from topomap.model import Traversability
from topomap.store.records import LabelRecord
from topomap.store.store import ORACLE_ANNOTATOR, Store


def test_labelled_today_leaves_out_the_oracle(site_db: tuple[Path, int]) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        oracle = [LabelRecord(e, Traversability.TRAVERSABLE, ORACLE_ANNOTATOR) for e in range(30)]
        store.add_labels(map_id, oracle)
        store.add_labels(map_id, [LabelRecord(40, Traversability.UNTRAVERSABLE, "bob")])
        built = store.load_built(map_id)
        assert built is not None
        session = ClientSession(1, "ann", MapContext(store.get_map("forest-a"), built.topo))
        labeler = Labeler(store, LeaseBook(labelled=store.labelled_among))
        labeler.next_edge(session)
        assert labeler.status(session).labelled_today == 1
        labeler.submit(session, Traversability.TRAVERSABLE)
        status = labeler.status(session)
    assert (status.labelled_today, status.by_annotator) == (2, 1)
    assert "2 labelled today" in status.describe()
