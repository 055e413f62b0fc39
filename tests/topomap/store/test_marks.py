"""topomap.store.marks: the explorer's runtime marks on edges."""

from __future__ import annotations

from pathlib import Path

import pytest
from store_factories import site_store

from topomap.errors import StoreError
from topomap.model import Traversability
from topomap.robot_config import RobotConfig
from topomap.store import LabelRecord

T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def test_runtime_marks_override_everything(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = site_store(tmp_path, robot)
    store.add_labels(map_id, [LabelRecord(edges[0], T, "ann")])
    store.add_runtime_mark(map_id, edges[0], U, "bc_timeout")
    assert store.load_map(map_id).edge(edges[0]).state is U
    with pytest.raises(StoreError, match="has no edge 99999"):
        store.add_runtime_mark(map_id, 99999, U, "intervention")
    store.close()
