"""topomap.store.labels: label snapshots and retractions."""

from __future__ import annotations

from pathlib import Path

import pytest
from store_factories import site_store

from topomap.errors import StoreError
from topomap.model import Traversability
from topomap.robot_config import RobotConfig
from topomap.store import LabelRecord

T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def test_snapshot_reproduces_labels_after_more_arrive(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = site_store(tmp_path, robot)
    [keep, undo_later] = store.add_labels(
        map_id, [LabelRecord(edges[0], U, "ann"), LabelRecord(edges[1], T, "ann")]
    )
    snapshot = store.snapshot_labels("first training run")
    store.add_labels(map_id, [LabelRecord(edges[2], T, "ann")])
    store.retract_label(undo_later)
    assert [lbl.id for lbl in store.labels(map_id, snapshot_id=snapshot)] == [keep, undo_later]
    assert [lbl.edge_index for lbl in store.labels(map_id)] == [edges[0], edges[2]]
    assert store.labelled_edges(map_id) == {edges[0], edges[2]}
    with pytest.raises(StoreError, match="no label snapshot 999"):
        store.labels(map_id, snapshot_id=999)
    store.close()
