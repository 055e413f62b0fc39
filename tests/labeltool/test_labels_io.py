"""labeltool.labels_io: label files in and out."""

from __future__ import annotations

from pathlib import Path

import pytest

from labeltool.labels_io import LabelFileError, load_labels, save_labels
from topomap.model import Traversability
from topomap.store.records import LabelRecord
from topomap.store.store import Store

T, U, X = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_labels_round_trip_through_file(
    site_db: tuple[Path, int], tmp_path: Path, suffix: str
) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        topo = store.load_map(map_id)
        store.add_labels(
            map_id, [LabelRecord(5, T, "ann", "clear, path"), LabelRecord(7, X, "bob")]
        )
        path = tmp_path / f"labels{suffix}"
        assert save_labels(path, topo, store.labels(map_id)) == 2
        records = load_labels(path, topo)
    assert records == [LabelRecord(5, T, "ann", "clear, path"), LabelRecord(7, X, "bob")]


def test_label_import_rejects_wrong_end_nodes(site_db: tuple[Path, int], tmp_path: Path) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        topo = store.load_map(map_id)
    a, b = (int(x) for x in topo.edges[5])
    path = tmp_path / "bad.csv"
    path.write_text(f"edge_index,a,b,state,annotator\n5,{a},{b + 1},traversable,ann\n")
    with pytest.raises(LabelFileError, match=rf"bad.csv: row 2: edge 5 joins nodes \({a}, {b}\)"):
        load_labels(path, topo)
    path.write_text(f"edge_index,a,b,state,annotator\n5,{a},{b},maybe,ann\n")
    with pytest.raises(LabelFileError, match="row 2: state: 'maybe' is not a Traversability"):
        load_labels(path, topo)
