"""labeltool.cli: the review, export-labels and import-labels commands."""

from __future__ import annotations

import json
from pathlib import Path

from labeltool.cli import export_labels, import_labels, review
from topomap.model import Traversability
from topomap.store.records import LabelRecord
from topomap.store.store import Store


def test_review_command_writes_json_without_model(
    site_db: tuple[Path, int], tmp_path: Path
) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        store.add_labels(map_id, [LabelRecord(3, Traversability.TRAVERSABLE, "ann"),
                                  LabelRecord(3, Traversability.TRAVERSABLE, "bob")])  # fmt: skip
    review(str(db), "forest-a", tmp_path / "review")
    data = json.loads((tmp_path / "review" / "review.json").read_text())
    assert data["confusion"] is None
    assert data["agreement"] == [
        {"annotators": ["ann", "bob"], "edges": 1, "observed": 1.0, "kappa": 1.0}
    ]


def test_export_then_import_command_doubles_labels(
    site_db: tuple[Path, int], tmp_path: Path
) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        store.add_labels(map_id, [LabelRecord(4, Traversability.UNTRAVERSABLE, "ann", "log")])
    export_labels(str(db), "forest-a", tmp_path / "labels.parquet")
    import_labels(str(db), "forest-a", tmp_path / "labels.parquet")
    with Store.open(db) as store:
        stored = store.labels(map_id)
    assert [(s.edge_index, s.state, s.comment) for s in stored] == [
        (4, Traversability.UNTRAVERSABLE, "log")
    ] * 2
